"""requirements.lock: parsed exactly, drift named package by package, and `make install` honoured."""
from __future__ import annotations

from bench.run import envlock


def test_read_lock_parses_pins_and_skips_comments(tmp_path):
    lock = tmp_path / "requirements.lock"
    lock.write_text("# header\nNumPy==2.4.6\ndm_control==1.0.53\ntorch==2.13.0+cpu  # cpu build\n\n")
    assert envlock.read_lock(lock) == {"numpy": "2.4.6", "dm-control": "1.0.53", "torch": "2.13.0+cpu"}


def test_drift_names_changed_and_missing_packages(tmp_path):
    lock = tmp_path / "requirements.lock"
    lock.write_text("mujoco==4.1.0\ndm-control==1.0.53\nnumpy==2.4.6\n")
    have = {"mujoco": "4.0.0", "dm_control": "1.0.53"}   # numpy missing, mujoco changed
    assert envlock.drift(lock, have) == [
        {"package": "mujoco", "locked": "4.1.0", "installed": "4.0.0"},
        {"package": "numpy", "locked": "2.4.6", "installed": None},
    ]
    assert envlock.drift(lock, {"mujoco": "4.1.0", "dm-control": "1.0.53", "numpy": "2.4.6", "extra": "1"}) == []
    assert envlock.drift(tmp_path / "nope.lock", have) == [{"package": "lock", "locked": None, "installed": None}]


def test_repository_lock_pins_the_numerical_stack_and_is_installed():
    pins = envlock.read_lock()
    for name in ("mujoco", "dm-control", "gymnasium", "numpy", "torch", "stable-baselines3", "rliable"):
        assert name in pins, f"requirements.lock does not pin {name}"
    assert pins["torch"].startswith("2.13.0")   # the CPU build on this machine's disk
    assert "locobench" not in pins
    # make install installs exactly the lock: the numbers that the reference results came from
    stack = {r["package"]: r for r in envlock.drift() if r["package"] in
             {"mujoco", "mujoco-core", "dm-control", "gymnasium", "numpy", "torch", "stable-baselines3", "scipy"}}
    assert stack == {}, f"installed packages differ from requirements.lock (run make install): {stack}"


def test_report_flags_packages_that_differ_from_the_lock():
    from bench.report.report import lock_lines

    assert lock_lines([{}]) == ["environment vs requirements.lock: not recorded by these runs"]
    assert "identical in all 2 runs" in lock_lines([{"lock_drift": []}, {"lock_drift": []}])[0]
    lines = lock_lines([{"lock_drift": []}, {"lock_drift": [{"package": "mujoco", "locked": "4.1.0",
                                                             "installed": "4.0.0"}]}])
    assert lines[0].startswith("environment vs requirements.lock: DIFFERS")
    assert lines[1:] == ["  ! mujoco: locked 4.1.0, installed 4.0.0"]


def test_provenance_records_the_drift():
    from bench.run import provenance

    rec = provenance.collect(provenance.Clock().stop(), 0)
    assert rec["lock_drift"] == envlock.drift()
