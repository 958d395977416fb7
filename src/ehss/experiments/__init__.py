"""The paper's experiments: a registry of frozen specs and the runner that reproduces them."""

from .registry import QUICK, REGISTRY, ExperimentSpec, load_config, resolve
from .runner import Reproduction, reproduce, ultimate_bound

__all__ = [
    "ExperimentSpec",
    "REGISTRY",
    "QUICK",
    "resolve",
    "load_config",
    "Reproduction",
    "reproduce",
    "ultimate_bound",
]
