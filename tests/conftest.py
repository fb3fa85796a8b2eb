"""Shared fixtures: robots are loaded lazily (never at import) and once per session."""
import os

import numpy as np
import pinocchio as pin
import pytest

from problems.robot import Robot

# no background compiler runs (problems/codegen.py: the -O2 build of a large function) competes with the tests
# for the cores; the tests that exercise it set the variable themselves
os.environ.setdefault("IDDP_BENCH_BACKGROUND_BUILDS", "0")


@pytest.fixture(scope="session")
def robots():
    cache = {}

    def get(name: str, actuated=None) -> Robot:
        key = (name, tuple(actuated) if actuated else None)
        if key not in cache:
            cache[key] = Robot(name, actuated=actuated)
        return cache[key]

    return get


def random_state(robot: Robot, rng: np.random.Generator, v_scale: float = 1.0) -> np.ndarray:
    """A random (q, v) with a finite free-flyer translation range."""
    m = robot.model.copy()
    if robot.has_free_flyer:
        m.lowerPositionLimit[:3], m.upperPositionLimit[:3] = -1.0, 1.0
    lo, hi = np.maximum(m.lowerPositionLimit, -np.pi), np.minimum(m.upperPositionLimit, np.pi)
    q = pin.randomConfiguration(m, lo, hi)
    return np.concatenate([q, v_scale * rng.standard_normal(robot.nv)])


def write_method_yaml(directory, name: str, solver: str, integrator: str, label: str, group: str, order: int):
    """``<directory>/<name>.yaml``: a method (solver, integrator) with its ``table_row`` (runners/methods.py)."""
    from pathlib import Path

    path = Path(directory) / f"{name}.yaml"
    path.write_text(f"# @package _global_\ndefaults:\n  - override /solver: {solver}\n"
                    f"  - override /integrator: {integrator}\n"
                    f'table_row: {{label: "{label}", integrator_label: {integrator}, group: {group}, order: {order}}}\n')
    return path
