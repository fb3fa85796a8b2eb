"""The binary stack Crocoddyl needs works (pin 4.1.0 + crocoddyl 3.2.1 segfaults).

Run in a subprocess so an incompatible install fails this test loudly instead of
killing the whole pytest process.
"""
import subprocess
import sys

import pytest

SCRIPT = r"""
import numpy as np
import crocoddyl, pinocchio as pin, example_robot_data as erd
import mim_solvers  # after crocoddyl: it resolves the shared libraries crocoddyl loads

model = erd.load("ur5").model
state = crocoddyl.StateMultibody(model)
actuation = crocoddyl.ActuationModelFull(state)
costs = crocoddyl.CostModelSum(state, actuation.nu)
costs.addCost("grav", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelControlGrav(state, actuation.nu)), 1.0)
dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
data = dam.createData()
q = pin.neutral(model) + 0.1
x = np.concatenate([q, np.zeros(model.nv)])
u = np.zeros(model.nv)
dam.calc(data, x, u)
dam.calcDiff(data, x, u)
g = pin.computeGeneralizedGravity(model, model.createData(), q)
assert abs(data.cost - 0.5 * g @ g) < 1e-9 * max(1.0, g @ g), (data.cost, 0.5 * g @ g)
a = pin.aba(model, model.createData(), q, np.zeros(model.nv), u)
assert np.allclose(data.xout, a, atol=1e-9)
print("OK", pin.__version__, crocoddyl.__version__)
"""


def test_crocoddyl_free_fwd_dynamics_and_control_grav_in_subprocess():
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        pytest.fail(f"Crocoddyl stack check failed (return code {proc.returncode}; a negative code is a signal, "
                    f"e.g. -11 = segfault: check the pin/crocoddyl pins in pyproject.toml)\n"
                    f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}")
    assert proc.stdout.startswith("OK"), proc.stdout
