"""Plugin discovery: built-in library, entry points, plugins dir, --plugin files and modules."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest
from plugin_sources import GOOD_PLUGIN as GOOD

import constraint_lab as cl


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / f"{name}.py"
    path.write_text(textwrap.dedent(text))
    return path


def test_builtin_library_loads_first(stdlib):
    assert {"distance", "angle"} <= set(stdlib)
    info = stdlib.plugin_of("angle")
    assert info.kind == "builtin" and info.source.endswith("angle.py")


def test_plugins_dir_and_explicit_file(tmp_path):
    d = tmp_path / "plugins"
    d.mkdir()
    write(d, "mine", GOOD.format(name="mine"))
    write(d, "_helper", "raise RuntimeError('never loaded: underscore files are not plugins')")
    extra = write(tmp_path, "extra", GOOD.format(name="extra"))
    reg = cl.load(plugins=[extra], plugins_dir=d, entry_points=False)
    assert {"mine", "extra"} <= set(reg)
    assert reg.plugin_of("mine").kind == "directory"
    assert reg.plugin_of("extra").kind == "file"
    assert reg.plugin_of("extra").source == str(extra)
    kinds = [p.kind for p in reg.plugins]
    assert kinds.index("builtin") < kinds.index("directory") < kinds.index("file")


def test_default_plugins_dir_is_cwd_plugins(tmp_path, monkeypatch):
    (tmp_path / "plugins").mkdir()
    write(tmp_path / "plugins", "local", GOOD.format(name="local"))
    monkeypatch.chdir(tmp_path)
    assert "local" in cl.load(entry_points=False)
    assert "local" not in cl.load(entry_points=False, plugins_dir=False)


def test_module_plugin(tmp_path, monkeypatch):
    write(tmp_path, "my_module_plugin", GOOD.format(name="from_module"))
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = cl.load(plugins=["my_module_plugin"], plugins_dir=False, entry_points=False)
    assert reg.plugin_of("from_module").kind == "module"


def test_real_entry_point(tmp_path, monkeypatch):
    """A dist-info on sys.path is an installed distribution as far as importlib.metadata goes."""
    write(tmp_path, "ep_plugin_mod", GOOD.format(name="from_entry_point"))
    info = tmp_path / "ep_dist-1.2.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ep-dist\nVersion: 1.2.3\n")
    (info / "entry_points.txt").write_text("[constraint_lab]\nmy_ep = ep_plugin_mod\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = cl.load(plugins_dir=False)
    plugin = reg.plugin_of("from_entry_point")
    assert plugin.kind == "entry point"
    assert plugin.version == "1.2.3"
    assert "my_ep" in plugin.source and "ep-dist 1.2.3" in plugin.source
    assert "from_entry_point" not in cl.load(plugins_dir=False, entry_points=False)


BROKEN = {
    "syntax": "def broken(:\n",
    "importer": "import no_such_module_anywhere\n",
    "badsig": "import constraint_lab as cl\n@cl.hookimpl\ndef constraint_lab_constraints(unexpected):\n    return []\n",
    "raiser": "import constraint_lab as cl\n@cl.hookimpl\ndef constraint_lab_constraints():\n    raise RuntimeError('boom')\n",
    "notconstraint": "import constraint_lab as cl\n@cl.hookimpl\ndef constraint_lab_constraints():\n    return [lambda a, b: 0]\n",
    "typo": "import constraint_lab as cl\n@cl.hookimpl\ndef constraint_lab_constraint():\n    return []\n",
}
EXPECTED = {
    "syntax": "syntax error at line 1",
    "importer": "ModuleNotFoundError: No module named 'no_such_module_anywhere'",
    "badsig": "invalid hook",
    "raiser": "constraint_lab_constraints() raised: RuntimeError: boom",
    "notconstraint": "not a constraint",
    "typo": "unknown hook(s) constraint_lab_constraint",
}


def test_broken_plugins_are_isolated_and_named(tmp_path):
    d = tmp_path / "plugins"
    d.mkdir()
    for name, text in BROKEN.items():
        write(d, name, text)
    write(d, "zgood", GOOD.format(name="survivor"))
    reg = cl.load(plugins_dir=d, entry_points=False)
    assert "survivor" in reg
    errors = {Path(p.source).stem: p.error for p in reg.errors}
    assert set(errors) == set(BROKEN)
    for name, fragment in EXPECTED.items():
        assert fragment in errors[name], (name, errors[name])
        assert str(d / f"{name}.py") in errors[name]
    with pytest.raises(cl.PluginError, match=r"and 5 more"):
        cl.load(plugins_dir=d, entry_points=False, strict=True)


def test_duplicate_names_name_both_sources(tmp_path):
    one = write(tmp_path, "one", GOOD.format(name="twin"))
    two = write(tmp_path, "two", GOOD.format(name="twin"))
    with pytest.raises(cl.DuplicateConstraintError) as info:
        cl.load(plugins=[one, two], plugins_dir=False, entry_points=False)
    assert str(one) in str(info.value) and str(two) in str(info.value)


def test_copy_of_builtin_in_plugins_dir_loads_once(tmp_path, stdlib):
    d = tmp_path / "plugins"
    d.mkdir()
    src = Path(stdlib.plugin_of("angle").source)
    (d / "angle.py").write_bytes(src.read_bytes())  # e.g. ./plugins of a source checkout
    reg = cl.load(plugins_dir=d, entry_points=False)
    assert reg.plugin_of("angle").kind == "builtin"


def test_missing_paths_are_reported(tmp_path):
    reg = cl.load(plugins=[tmp_path / "nope.py", "not a module!"], plugins_dir=tmp_path / "none", entry_points=False)
    messages = " ".join(p.error for p in reg.errors)
    assert "nope.py: no such file" in messages
    assert "no such directory" in messages
    assert "neither an existing .py file nor a module name" in messages


def test_select_globs(stdlib):
    chosen, unmatched = stdlib.select(["dist*", "nothing"])
    assert [c.name for c in chosen] == ["distance"]
    assert unmatched == ["nothing"]
