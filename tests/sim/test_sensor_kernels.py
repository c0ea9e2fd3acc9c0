"""The compiled sensor plan and sampling of one camera-frame interval (uamtool.sim.sensors).

Oracles: a plain step-by-step loop over MuJoCo's clock for the plan, numpy's ``rng.normal`` per
block (the draw the simulator's noise must equal bit for bit) for the samples, and for the whole
closed loop its own Python source run by the interpreter (``NUMBA_DISABLE_JIT=1``).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.sim.sensors import plan_interval, sample_interval

seeds = st.integers(0, 2**32 - 1)


def _plan_by_steps(t, dt, end, next_frame, periods, nexts):
    """Step the clock one dt at a time and write down every due sample (the oracle)."""
    nexts = list(nexts)
    samples = [[], [], []]
    snaps = []
    k, tk = 0, t
    while tk < end:
        due = [s for s in range(3) if tk + 1e-9 >= nexts[s]]
        for s in due:
            samples[s].append((k, tk))
            nexts[s] += periods[s]
        if due:
            snaps.append(k)
        if tk + 1e-9 >= next_frame:
            return k, snaps if snaps and snaps[-1] == k else [*snaps, k], samples, nexts, True
        tk += dt
        k += 1
    return k, snaps if snaps and snaps[-1] == k else [*snaps, k], samples, nexts, False


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([0.001, 0.002, 0.0005]), st.integers(0, 500), st.sampled_from([10.0, 25.0, 14.0, 30.0]),
       st.lists(st.sampled_from([50.0, 100.0, 200.0, 250.0, 400.0]), min_size=3, max_size=3),
       st.floats(0.0, 0.05), st.booleans())
def test_plan_is_the_step_by_step_clock(dt, k0, rate, rates, lag, ends_early):
    t = 0.0
    for _ in range(k0):  # the clock as MuJoCo advances it
        t += dt
    periods = np.array([1.0 / r for r in rates])
    nexts = np.array([t + lag * (s + 1) / 3 for s in range(3)])
    next_frame = t + 1.0 / rate
    end = t + (0.5 / rate if ends_early else 10.0) - 1e-9
    n = int(np.ceil(1.0 / rate / dt)) + 4
    at, rows, times, counts = np.zeros(n, np.int64), np.zeros((3, n), np.int64), np.zeros((3, n)), np.zeros(3, np.int64)
    got_nexts = nexts.copy()
    steps, n_at, due = plan_interval(t, dt, end, next_frame, periods, got_nexts, at, rows, times, counts)
    k, snaps, samples, want_nexts, want_due = _plan_by_steps(t, dt, end, next_frame, periods, nexts)
    assert (steps, due) == (k, want_due)
    assert at[:n_at].tolist() == snaps
    assert got_nexts.tolist() == want_nexts  # the same float additions
    for s in range(3):
        assert [(int(at[r]), tk) for r, tk in zip(rows[s, :counts[s]], times[s, :counts[s]])] == samples[s]


def test_plan_refuses_an_interval_longer_than_its_buffers():
    at, rows, times, counts = np.zeros(5, np.int64), np.zeros((3, 5), np.int64), np.zeros((3, 5)), np.zeros(3, np.int64)
    steps, _, _ = plan_interval(0.0, 0.001, 1.0, 0.04, np.full(3, 0.01), np.zeros(3), at, rows, times, counts)
    assert steps == -1


@settings(max_examples=100, deadline=None)
@given(seeds, st.integers(0, 10), st.integers(0, 4), st.integers(0, 2), st.integers(1, 7))
def test_samples_are_numpys_normal_draws_per_block(seed, ni, nm, nj, dof):
    rng = np.random.default_rng(seed)
    nq, nv, ns = 7 + dof, 6 + dof, 6
    snaps = rng.normal(size=(12, nq + nv + ns))
    snaps[:, 3:7] /= np.linalg.norm(snaps[:, 3:7], axis=1, keepdims=True)
    rows = np.zeros((3, 12), np.int64)
    for s, n in enumerate((ni, nm, nj)):
        rows[s, :n] = np.sort(rng.integers(0, 12, n))
    counts = np.array([ni, nm, nj])
    cols = np.array([nq + 3, nq + nv + 3, 0, 7])
    bias, std, offsets = rng.normal(size=3), np.abs(rng.normal(size=5)), rng.normal(size=dof)
    out = [np.zeros((12, 3)) for _ in range(4)] + [np.zeros((12, 4)), np.zeros((12, dof))]
    gyro_sum = rng.normal(size=3)
    want_sum = gyro_sum.copy()
    z = np.random.default_rng(seed + 1).standard_normal(6 * (ni + nm) + dof * nj)
    sample_interval(snaps, rows, counts, z, cols, bias, std, offsets, *out, gyro_sum)
    # the oracle: one rng.normal per block, in the documented order, as numpy expressions
    r = np.random.default_rng(seed + 1)
    X = snaps[rows[0, :ni]]
    gyro = X[:, nq + 3:nq + 6] + bias + r.normal(0.0, std[0], (ni, 3))
    accel = X[:, nq + nv + 3:nq + nv + 6] + r.normal(0.0, std[1], (ni, 3))
    X = snaps[rows[1, :nm]]
    pos = X[:, 0:3] + r.normal(0.0, std[2], (nm, 3))
    rotvec = r.normal(0.0, std[3], (nm, 3))
    q = snaps[rows[2, :nj]][:, 7:7 + dof] + r.normal(0.0, std[4], (nj, dof)) + offsets
    for got, want in zip(out, (gyro, accel, pos, rotvec, X[:, 3:7], q)):
        np.testing.assert_array_equal(got[:len(want)], want)
    if ni:
        want_sum += gyro.sum(axis=0)
    np.testing.assert_array_equal(gyro_sum, want_sum)


_RUN = """
import hashlib, sys
import numpy as np
from uamtool.sim.scenario import load_scenario
from uamtool.sim.simulation import Simulation

class Sink:
    def __init__(self):
        self.h = hashlib.sha256()
    def add(self, *xs):
        for x in xs:
            if isinstance(x, (tuple, list)):
                self.add(*x)
            else:
                self.h.update(np.asarray(x, dtype=float).tobytes())
    def sensor(self, kind, t, value):
        self.add(t, value)
    def frame(self, rec):
        r = rec.result
        self.add(r.t, r.command, r.pose.T_cam_obj if r.pose is not None else 0.0, rec.true_errors)

sink = Sink()
Simulation(load_scenario(sys.argv[1]).with_overrides({"duration": 2.0}), stack="4", vision="ideal", seed=3).run(sink)
print(sink.h.hexdigest())
"""


@pytest.mark.slow  # two fresh interpreters, one with numba off
@pytest.mark.parametrize("scenario", ["grasp", "plug"])
def test_the_compiled_closed_loop_gives_the_bits_of_its_interpreted_source(scenario):
    """NUMBA_DISABLE_JIT=1 runs the Python source of every compiled kernel (sensor plan and samples, corner
    projection, the estimator's IPPE, scoring and Gauss-Newton, the flight loops, the law): an ideal-vision run
    gives the same sensor samples, poses, commands and true errors, bit for bit."""
    def run(disable: str) -> str:
        env = {**os.environ, "NUMBA_DISABLE_JIT": disable, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        res = subprocess.run([sys.executable, "-c", _RUN, scenario], capture_output=True, text=True, env=env)
        assert res.returncode == 0, res.stderr
        return res.stdout.strip()

    assert run("1") == run("0")
