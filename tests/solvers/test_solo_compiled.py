"""Solo compiled: its exact stage derivatives are large enough to be built at `-O0`
(`problems/codegen.py:LARGE_FUNCTION`), and the compiled path gives the iterates of CasADi's virtual
machine. Both evaluate the same IEEE operations in the same order (no fast-math, no FMA contraction at
-O0 on x86-64, one libm in the process), so the iterates are equal, not close; so are those of the compiled
loop evaluating the stages on several threads (`solver.threads`), and of the loop evaluating them four stages per
operation with the lanes library (`problems/lanes.py`), which a first run builds in the background and the test
builds itself (background builds are off in the tests)."""
import numpy as np

from integrators.variational import ConstrainedVariationalIntegrator
from problems import codegen, lanes, ocp as ocp_module
from problems.solo8_bowing import build
from problems.spec import transcribe
from solvers.iddp import IDDP


def test_solo8_compiled_gives_the_virtual_machines_iterates(tmp_path):
    spec = build(T=0.2, bow_time=0.1)  # a short horizon: N = 4 at dt = 0.05, the stage functions of the full task
    integrator = ConstrainedVariationalIntegrator()
    stage, _ = transcribe(spec, integrator, 0.05, compile=False).batched_derivatives.symbolic(True)
    assert stage.n_instructions() > codegen.LARGE_FUNCTION and codegen.flags_for(stage) == codegen.LARGE_FLAGS
    ocp_module.forget_one_stage_functions()  # this process's other structures (and their lanes libraries) out of the way
    runs = {(c, n): IDDP(compile=c, cache_dir=str(tmp_path), max_iter=10, threads=n).solve_problem(spec, integrator,
                                                                                                0.05)
            for c, n in ((False, 1), (True, 1), (True, 3))}  # 3 threads: blocks of 1, 1 and 2 of the 4 stages
    assert not any(lib for lib, _, _ in ocp_module._LANES.values())  # background builds off: no lanes library yet
    lanes.built_library(stage, tmp_path)
    ocp_module.forget_one_stage_functions()
    for n in (1, 3):
        runs["lanes", n] = IDDP(compile=True, cache_dir=str(tmp_path), max_iter=10, threads=n).solve_problem(
            spec, integrator, 0.05)
    assert any(lib for lib, _, _ in ocp_module._LANES.values())  # the runs found it
    ocp_module.forget_one_stage_functions()
    vm = runs[False, 1]
    for compiled in (runs[True, 1], runs[True, 3], runs["lanes", 1], runs["lanes", 3]):
        assert compiled.iterations == vm.iterations >= 3
        np.testing.assert_array_equal(compiled.xs, vm.xs)
        np.testing.assert_array_equal(compiled.us, vm.us)
        for a, b in zip(compiled.trace, vm.trace):
            assert a["primal_residual"] == b["primal_residual"] and a["dual_residual"] == b["dual_residual"]
