"""Settings for the whole suite."""

import importlib.util
from pathlib import Path
from types import ModuleType

from hypothesis import HealthCheck, settings

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"

# the suite runs on shared 2-core machines: a busy core must not fail a property test for being slow
settings.register_profile("shared-cpu", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("shared-cpu")


def load_script(name: str) -> ModuleType:
    """A script of ``scripts/`` imported as a module, to call its functions and ``main`` in tests."""
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
