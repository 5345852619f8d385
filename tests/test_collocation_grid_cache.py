"""The node-grid mesh functions of CollocationShooting are made once for every speed.

Over the whole common period the sub-step count does not depend on the speed, so one
instance evaluating many speeds (a Floquet scan's exact evaluations) reuses one grid. The
reference: a fresh instance per speed, which makes its grid anew; the monodromies must be the
same bits, and the shared grid must be read-only (no evaluation can change it for the next).
"""
import numpy as np

from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve.collocation_shooting import CollocationShooting


def test_shared_grid_gives_the_monodromy_of_a_fresh_instance():
    system = build(load("config1"), ModelSettings(case="III"))
    shared = CollocationShooting(system)
    speeds = (24.2, 66.0, 168.3)
    got = [shared.monodromy(f, system.period_revs / f) for f in speeds]
    assert len({shared.substeps(system.period_revs / f, f) for f in speeds}) == 1
    for f, Phi in zip(speeds, got):
        fresh = CollocationShooting(system).monodromy(f, system.period_revs / f)
        assert np.array_equal(Phi, fresh)
    (grid,) = shared._grids.values()
    assert not grid.flags.writeable
    # the forced maps read the same grid: the periodic response is that of a fresh instance
    f = 66.0
    w = shared.periodic_response(f, system.period_revs / f, ["pinion.y"])
    w_fresh = CollocationShooting(system).periodic_response(f, system.period_revs / f,
                                                            ["pinion.y"])
    assert np.array_equal(w.q, w_fresh.q)
