"""The registry over real entry points: discovery, broken plugins, duplicates, CLI."""

from __future__ import annotations

import subprocess
import sys

import pytest

import nicag
from nicag import plugins
from nicag.errors import DuplicatePluginError, PluginError, UnknownPluginError
from plugin_helpers import install_distribution, uninstall


def test_built_in_and_third_party_hands_are_listed():
    assert {"dlr_hit2", "test_gripper"} <= set(plugins.names("hands"))
    assert plugins.names("hands") == plugins.names(plugins.HANDS)
    info = {i.name: i for i in plugins.available("hands")}
    assert info["dlr_hit2"].distribution == "nicag"
    assert info["test_gripper"].distribution == "nicag_test_gripper"


def test_listing_does_not_import_plugins(tmp_path):
    root = install_distribution(
        tmp_path, "lazy_dist", {"nicag.hands": {"lazy_hand": "lazy_hand_module:factory"}},
        {"lazy_hand_module": "import sys\nsys.modules[__name__].imported = True\nraise ImportError('boom')\n"},
    )
    try:
        assert "lazy_hand" in plugins.names("hands")
        assert "lazy_hand_module" not in sys.modules
    finally:
        uninstall(root)


@pytest.fixture
def broken_plugins(tmp_path):
    root = install_distribution(
        tmp_path,
        "broken_dist",
        {
            "nicag.hands": {
                "import_fails": "no_such_module_xyz:factory",
                "returns_junk": "junk_hand:factory",
                "dlr_hit2": "junk_hand:factory",  # clashes with the built-in
            },
            "nicag.strategies": {"not_a_class": "junk_hand:factory", "not_a_strategy": "junk_hand:NotAStrategy"},
        },
        {"junk_hand": "def factory():\n    return 42\n\n\nclass NotAStrategy:\n    pass\n"},
    )
    yield root
    uninstall(root)


def test_broken_plugins_are_reported_and_do_not_block_others(broken_plugins):
    reports = {(r.info.name, r.info.distribution): r for r in plugins.validate("hands")}
    fails = reports[("import_fails", "broken_dist")]
    assert not fails.ok and "ModuleNotFoundError" in fails.error and "broken_dist" in fails.error
    assert "returned int, not a nicag.HandSpec" in reports[("returns_junk", "broken_dist")].error
    assert reports[("test_gripper", "nicag_test_gripper")].ok
    assert nicag.load_hand("test_gripper").spec.dof == 6
    with pytest.raises(PluginError, match="import_fails.*broken_dist.*ModuleNotFoundError"):
        plugins.load("hands", "import_fails")
    strategies = {r.info.name: r for r in plugins.validate("strategies")}
    assert "must be a class" in strategies["not_a_class"].error
    assert "(NotAStrategy) must subclass nicag.cl.Strategy" in strategies["not_a_strategy"].error
    from nicag.cl import strategy_class

    with pytest.raises(PluginError, match="NotAStrategy"):
        strategy_class("not_a_strategy")


def test_duplicate_names_raise_naming_both_distributions(broken_plugins):
    with pytest.raises(DuplicatePluginError, match="dlr_hit2.*claimed by.*broken_dist.*nicag"):
        nicag.load_hand("dlr_hit2")


def test_unknown_names_list_what_is_available():
    with pytest.raises(UnknownPluginError, match="no plugin 'dlr_hi2' in nicag.hands; available: .*did you mean dlr_hit2"):
        plugins.load("hands", "dlr_hi2")
    with pytest.raises(UnknownPluginError, match="unknown plugin group 'handz'"):
        plugins.names("handz")


def test_register_from_code():
    spec = nicag.load_hand("test_gripper").spec
    plugins.register("hands", "my_gripper", lambda: spec)
    try:
        assert "my_gripper" in plugins.names("hands")
        assert nicag.load_hand("my_gripper").spec is spec
        with pytest.raises(DuplicatePluginError):
            plugins.register("hands", "my_gripper", lambda: spec)
    finally:
        plugins.unregister("hands", "my_gripper")
    assert "my_gripper" not in plugins.names("hands")


def _cli(*args, env_path=None):
    env = None
    if env_path is not None:
        import os

        env = dict(os.environ, PYTHONPATH=str(env_path))
    return subprocess.run([sys.executable, "-m", "nicag.cli.main", *args], capture_output=True, text=True, env=env)


def test_cli_lists_and_validates():
    listed = _cli("plugins", "list")
    assert listed.returncode == 0 and "dlr_hit2" in listed.stdout and "nicag.strategies" in listed.stdout
    checked = _cli("plugins", "validate", "hands")
    assert checked.returncode == 0, checked.stdout + checked.stderr
    assert "ok     nicag.hands        dlr_hit2" in checked.stdout


def test_cli_validate_fails_on_a_broken_plugin_without_traceback(broken_plugins):
    result = _cli("plugins", "validate", env_path=broken_plugins)
    assert result.returncode == 1
    assert "BROKEN" in result.stdout and "import_fails" in result.stdout
    assert "Traceback" not in result.stdout + result.stderr


def test_cli_unknown_group_is_a_clean_error():
    result = _cli("plugins", "list", "handz")
    assert result.returncode == 1 and "unknown plugin group 'handz'" in result.stderr
    assert "Traceback" not in result.stderr
