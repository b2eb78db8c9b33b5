"""Tests of the scripts under analysis/, which are files, not a package."""

import importlib.util
import os
from types import ModuleType

ANALYSIS = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                        "analysis")


def analysis_script(name: str) -> ModuleType:
    """analysis/<name>.py, imported as a module."""
    spec = importlib.util.spec_from_file_location(name, os.path.join(ANALYSIS, f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
