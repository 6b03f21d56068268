"""The driver-call latency benchmark: its timed watchdog keeps the deadline, and a short run
reports each driver call of the trainer on the simulated arm."""

from __future__ import annotations

import time

import pytest

from benchmark.speed_watchdog import TimedWatchdog, main, measure
from real.interfaces import DriverTimeout


def test_timed_watchdog_records_each_call_and_still_enforces_the_deadline():
    watchdog = TimedWatchdog("test")
    try:
        assert watchdog.call(1.0, "quick", lambda x: x + 1, 41) == 42
        with pytest.raises(DriverTimeout, match="slow did not return within 20 ms"):
            watchdog.call(0.02, "slow", time.sleep, 0.2)
        quick, slow = watchdog.durations
        assert quick > 0 and 0.02 <= slow < 0.2  # an overrun counts to its deadline, not the sleep
    finally:
        watchdog.close()


def test_a_short_run_times_every_driver_call_of_the_trainer():
    r = measure(async_learner=False, steps=20, control_hz=20.0, batch_size=32, compile=False)
    assert r["error"] is None and r["deadline"] == pytest.approx(0.025)
    # each step at least reads the state and commands the arm; resets add their path
    assert len(r["durations"]) >= 2 * 20 and (r["durations"] > 0).all()


def test_main_prints_a_row_per_learner_mode(capsys):
    main(["--steps", "20", "--learner", "sync", "--batch-size", "32", "--no-compile"])  # its
    # exit code says whether a call overran its deadline: timing, which a unit test leaves alone
    out = capsys.readouterr().out.splitlines()
    assert out[1].split()[:2] == ["learner", "calls"] and out[2].split()[0] == "sync"
    with pytest.raises(SystemExit) as exit_info:
        main(["--steps", "5"])
    assert exit_info.value.code == 2
    assert "--steps must be at least 20 (learning starts at step 10), got 5" in (
        capsys.readouterr().err)
