"""The state record: the step's fast constructor makes the same record as the dataclass's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmguard.state import SwarmState, _record


def test_the_fast_record_is_the_dataclass_record():
    rng = np.random.default_rng(3)
    n = 7
    fields = dict(
        t=1.25, step=5, pos=rng.normal(size=(n, 3)), psi=rng.normal(size=n),
        gamma=rng.normal(size=n), speed=np.full(n, 20.0), swarm=np.zeros(n, np.int64),
        waypoint=np.ones(n, np.int64), partner=np.arange(n)[::-1].copy(),
        mode=np.zeros(n, np.int8), safety=None, knn_truncated=np.ones(n, np.int8),
        off_table=None,
    )  # fmt: skip
    names = [f.name for f in dataclasses.fields(SwarmState)]
    assert list(fields) == names  # _record takes every field, in order
    fast, slow = _record(*fields.values()), SwarmState(**fields)
    assert type(fast) is SwarmState
    for name in names:
        assert getattr(fast, name) is getattr(slow, name), name
    assert set(vars(fast)) == set(names)  # the same attributes, nothing more
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.t = 2.0  # still frozen
    assert fast.evolve(t=3.0).t == 3.0 and fast.n == n
