"""Plugins: hook specifications, discovery and the registry of constraints and scenes."""

from .hookspecs import hookimpl, hookspec
from .loader import load
from .registry import PluginInfo, Registry

__all__ = ["hookimpl", "hookspec", "load", "PluginInfo", "Registry"]
