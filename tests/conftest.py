"""Shared fixtures. A second, small hand (tests/fixtures/gripper) is installed as a
throwaway distribution with a real entry point, so every test parametrized over the
registered hands also runs on a hand that nicag has never seen."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

FIXTURES = Path(__file__).parent / "fixtures"
GRIPPER_URDF = FIXTURES / "gripper" / "gripper.urdf"

_GRIPPER_MODULE = f'''
import nicag

def test_gripper():
    return nicag.HandSpec.from_urdf({str(GRIPPER_URDF)!r}, name="test_gripper")
'''

_plugin_root: Path | None = None


def pytest_configure(config):
    global _plugin_root
    from plugin_helpers import install_distribution

    os.environ.setdefault("MUJOCO_GL", "osmesa")
    _plugin_root = Path(tempfile.mkdtemp(prefix="nicag-test-plugins-"))
    install_distribution(
        _plugin_root,
        "nicag_test_gripper",
        {"nicag.hands": {"test_gripper": "nicag_test_gripper_plugin:test_gripper"}},
        {"nicag_test_gripper_plugin": _GRIPPER_MODULE},
    )


def pytest_unconfigure(config):
    if _plugin_root is not None:
        shutil.rmtree(_plugin_root, ignore_errors=True)


def registered_hand_names() -> list[str]:
    from nicag import plugins

    return plugins.names(plugins.HANDS)


def pytest_generate_tests(metafunc):
    if "hand_name" in metafunc.fixturenames:
        metafunc.parametrize("hand_name", registered_hand_names())


@pytest.fixture
def hand(hand_name):
    import nicag

    return nicag.load_hand(hand_name)


@pytest.fixture(scope="session")
def dlr():
    import nicag

    return nicag.load_hand("dlr_hit2")
