import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


@pytest.fixture(scope="session")
def metaworld_suite():
    pytest.importorskip("metaworld")
    from harness import registry

    return registry.get("suites", "metaworld")()
