"""The driver's policy on a chunk's report (docs/model.md §7, §9), on synthetic reports: no
simulation, so every branch and their order is checked directly."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

import jaxbed  # noqa: F401  (float64)
from jaxbed import coupled, dem, guard, neighbors
from jaxbed.engine import Report
from jaxbed.state import State

CONFIG = dem.DEMConfig(box=(1e-3, 1e-3, 1e-3))  # N_c = 50, min 10 steps per period
DT = 1e-7
GAS_OK = coupled.GasReport(True, 1e-9, 0.1, 30, 1.0, 0.02)


def _state(error=0, z=0.5e-3):
    nb = SimpleNamespace(error=np.uint8(error))
    bodies = SimpleNamespace(position=np.array([[0.5e-3, 0.5e-3, z]]))
    return State(SimpleNamespace(step=7, dt=DT, neighbors=nb, bodies=bodies),
                 SimpleNamespace(time=0.01))


def _stiffness(steps_per_period):
    """ω² of a contact resolved by this many steps of DT per period (§7)."""
    return (2 * math.pi / (steps_per_period * DT)) ** 2


def _judge(finite=True, ratio=0.1, per_period=60.0, error=0, z=0.5e-3, gas=None, adaptive=True,
           gas_report=GAS_OK):
    engine = SimpleNamespace(config=CONFIG, gas=gas)
    report = Report(dem.StepInfo(ratio, _stiffness(per_period), finite),
                    gas_report if gas is not None else None)
    return guard.judge(engine, _state(), _state(error, z), report, adaptive)


def test_a_good_chunk_is_kept():
    assert _judge() == guard.Ok()
    assert guard.steps_per_period(0.0, DT) == math.inf


def test_each_failure_has_its_verdict():
    assert isinstance(_judge(finite=False).error, guard.NonFiniteError)
    assert _judge(error=neighbors.OVERFLOW.pairs) == guard.Reallocate()
    assert isinstance(_judge(ratio=0.9).error, guard.StabilityError)
    assert isinstance(_judge(z=2e-3).error, guard.DomainError)


def test_an_under_resolved_contact_retries_when_adaptive_and_fails_when_fixed():
    """Adaptive: below max(min_steps_per_period, N_c/2) = 25 steps, rerun with Δt = T/N_c."""
    retry = _judge(per_period=20.0)
    assert isinstance(retry, guard.Retry)
    assert retry.dt_limit == pytest.approx(20.0 * DT / CONFIG.steps_per_period, rel=1e-12)
    assert _judge(per_period=20.0, adaptive=False) == guard.Ok()  # fixed Δt: 20 >= 10 is stable
    fail = _judge(per_period=5.0, adaptive=False)
    assert isinstance(fail.error, guard.StabilityError) and fail.locate


def test_the_order_of_the_checks():
    """Non-finite values first (nothing else is trustworthy), then an overflow (a rerun with
    larger buffers can change everything else), then the contacts, the box and the gas."""
    assert isinstance(_judge(finite=False, error=neighbors.OVERFLOW.pairs).error,
                      guard.NonFiniteError)
    assert _judge(error=neighbors.OVERFLOW.cells, ratio=0.9) == guard.Reallocate()
    assert isinstance(_judge(ratio=0.9, z=2e-3).error, guard.StabilityError)


def test_a_gas_solve_that_missed_its_tolerance_fails_without_a_replay():
    gas = SimpleNamespace(pressure_tol=1e-6, max_iterations=2)
    fail = _judge(gas=gas, gas_report=GAS_OK._replace(converged=False, iterations=2))
    assert isinstance(fail.error, guard.GasSolverError) and not fail.locate
    assert "max_iterations = 2" in str(fail.error)
    assert _judge(gas=gas) == guard.Ok()


def test_combine_decides_for_the_batch():
    """Failed members go; then an overflow anywhere grows every buffer (before any Δt retry:
    the overflowed chunk dropped contacts); else the smallest Δt limit asked; else keep."""
    fail = guard.Fail(guard.StabilityError("x"))
    assert guard.combine([guard.Ok()]) == guard.Batch((), guard.Ok())
    assert guard.combine([guard.Ok(), guard.Retry(2e-7), guard.Retry(1e-7)]) == \
        guard.Batch((), guard.Retry(1e-7))
    assert guard.combine([guard.Retry(1e-7), guard.Reallocate(), fail]) == \
        guard.Batch((2,), guard.Reallocate())
    assert guard.combine([fail, guard.Ok(), fail]) == guard.Batch((0, 2), guard.Ok())
