"""Authoring constraints: the ``@cl.constraint`` decorator, param specs, params solved from a pose."""
