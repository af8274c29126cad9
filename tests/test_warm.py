"""The kernels' warm-up ahead of use (lcons.kernels.warm): after it, every entry point a run of either
group loads is in numba's cache, so a run (or a test worker) compiles nothing."""

import pytest

from lcons.kernels import cache_is_warm, unavailable_reason
from lcons.kernels.warm import GROUPS, warm


@pytest.mark.skipif(unavailable_reason() is not None, reason="numba unavailable")
@pytest.mark.parametrize("k", range(len(GROUPS)))
def test_warm_leaves_every_entry_point_of_a_group_cached(k):
    group = GROUPS[k]
    dim = group.dim
    warm(group)  # from the cache when the suite's start warmed it (tests/conftest.py), else it compiles
    assert cache_is_warm(False, dim) and cache_is_warm(True, dim) and cache_is_warm(True, dim, switching=True)
    assert cache_is_warm(False, dim, threaded=True) and cache_is_warm(True, dim, threaded=True)  # the parallel stages


@pytest.mark.skipif(unavailable_reason() is not None, reason="numba unavailable")
def test_a_stepper_loads_the_kernels_once_a_process_for_each_kind_of_run(monkeypatch):
    """FusedRKMK.warm_up runs the kernels once for each kind of arguments (a sweep's members of one
    kind load them once, not once a member: other gains and agent counts), and again for a kind it
    has not seen: adaptive steps, the switching segments, a driven reference, the other group."""
    from pathlib import Path

    import lcons.kernels.stepper as stepper_module
    from lcons.integrators.rkmk import State
    from lcons.integrators.tableau import get_tableau
    from lcons.scenario.build import load_scenario
    from lcons.simulate import stepper_for

    monkeypatch.setattr(stepper_module, "_WARM", set())
    runs = []
    real = stepper_module.FusedRKMK._warm_up
    monkeypatch.setattr(stepper_module.FusedRKMK, "_warm_up",
                        lambda self, *args: runs.append(args[1:]) or real(self, *args))
    configs = Path(__file__).parent.parent / "configs"

    def warm_up(config, adaptive=False, switching=False, changes=()):
        problem = load_scenario(configs / f"{config}.yaml", list(changes)).problem
        stepper, _ = stepper_for(problem.law, get_tableau(problem.method), "compiled")
        ref = problem.law.reference
        stepper.warm_up(State(problem.g0, problem.v0, None if ref is None else ref.g0), adaptive, switching)

    warm_up("obj1")
    warm_up("obj1", changes=["controller.Kp=3", "agents.count=7", "agents.initial={random: {seed: 1}}"])
    assert runs == [(False, False)]  # other numbers, another size: the same kernels
    dop853 = ["integrator.method=rkmk-dop853", "integrator.dt=null", "integrator.rtol=1e-8"]
    warm_up("obj1", adaptive=True, changes=dop853)
    warm_up("obj1", adaptive=True, switching=True, changes=dop853)
    warm_up("obj1", adaptive=True, switching=True, changes=dop853)
    warm_up("obj3")  # a driven reference
    warm_up("se3-obj2", changes=["integrator.method=rkmk4", "integrator.dt=0.01", "integrator.rtol=null"])
    assert runs == [(False, False), (True, False), (True, True), (False, False), (False, False)]
