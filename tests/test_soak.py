"""``handeyed soak``: the schedule parser, the gap accounting, and short real soaks.

The accounting is shown on hand-made seq streams (a gap inside a declared window, outside any,
inside an undeclared one, beside a fault that may lose nothing). The soak itself runs for real
(the daemon in its own process on an emulated glove, a router killed and restarted, a counting
subscriber): one fault of every kind passes and its report adds up; a fault whose window is not
declared makes it fail, naming the silent gap.
"""

from __future__ import annotations

import json
import subprocess
import sys
from array import array

import pytest

from handeyed.errors import ConfigError
from handeyed.soak.accounting import Injected, SeqRecorder, account, find_gaps
from handeyed.soak.schedule import (
    BEFORE_S,
    DEFAULT_CYCLE,
    KINDS,
    Fault,
    default_schedule,
    parse_duration,
    parse_schedule,
)

NS = 1_000_000_000
PERIOD_NS = 10_000_000  # 100 Hz


# --- the schedule ---------------------------------------------------------------------------------


def test_schedule_text_round_trips_with_durations_and_parameters():
    faults = parse_schedule(
        "garbage@5s/bytes=64, unplug@12s+1.5s, stall@20s+250ms, router@0.5m+1s", run_s=60
    )
    assert [str(f) for f in faults] == [
        "garbage@5s/bytes=64",
        "unplug@12s+1.5s",
        "stall@20s+0.25s",
        "router@30s+1s",
    ]
    assert faults[0].param("bytes") == 64
    assert faults[1].duration_s == 1.5
    assert parse_schedule("drop@1s", run_s=5)[0].param("bytes") == KINDS["drop"].params["bytes"]
    assert parse_schedule("stall@1s", run_s=5)[0].duration_s == KINDS["stall"].duration_s


def test_default_schedule_cycles_every_kind_and_keeps_windows_apart():
    faults = default_schedule(30 * 60)
    kinds = {f.kind for f in faults}
    assert kinds == set(KINDS)
    per_cycle = len(DEFAULT_CYCLE)
    assert len(faults) >= 40 * per_cycle  # 30 minutes of 40-second cycles
    for a, b in zip(faults, faults[1:], strict=False):
        assert b.at_s >= a.at_s + a.duration_s + a.allowance_s, (a, b)
    assert all(f.at_s + f.duration_s + f.allowance_s <= 30 * 60 for f in faults)
    assert "router" not in {f.kind for f in default_schedule(120, client_mode=False)}
    assert parse_schedule("default", run_s=120) == default_schedule(120)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("", "no faults given"),
        ("earthquake@1s", "unknown fault 'earthquake'"),
        ("garbage", "is not KIND@TIME"),
        ("garbage@soon", "is not a time"),
        ("garbage@1s+2s", "instant, it takes no duration"),
        ("stall@1s+0s", "duration must be positive"),
        ("garbage@1s/colour=red", "unknown parameter 'colour=red'"),
        ("garbage@1s/bytes=-3", "bytes must be a positive whole number"),
        ("garbage@1s/bytes=lots", "bytes must be a positive whole number"),
        ("unplug@1s+2s,garbage@2s", "starts inside unplug@1s+2s's loss window"),
        ("garbage@5s,stall@1s", "starts inside garbage@5s's loss window"),
        ("stall@9s+5s", "ends after the fault phase"),
    ],
)
def test_bad_schedules_are_refused_naming_the_option(text, says):
    with pytest.raises(ConfigError) as err:
        parse_schedule(text, run_s=10)
    assert err.value.key == "--faults"
    assert says in str(err.value)
    assert str(err.value).startswith("command line: --faults: ")


def test_a_streaming_daemon_gives_a_stall_a_longer_window():
    # It notices the silence only after the reply timeout and restarts the stream with a
    # handshake, which a glove still silent makes wait for another timeout.
    text = "stall@1s+1s,garbage@3s"
    assert [f.allowance_s for f in parse_schedule(text, run_s=10)] == [0.7, 0.2]
    with pytest.raises(ConfigError, match="starts inside stall@1s\\+1s's loss window"):
        parse_schedule(text, run_s=10, mode="stream")
    stall = parse_schedule("stall@1s+1s", run_s=10, mode="stream")[0]
    assert stall.allowance_s == 1.5
    assert Injected(stall, 0, NS).window_ns() == (-round(BEFORE_S * NS), NS + round(1.5 * NS))
    assert all(f.mode == "stream" for f in default_schedule(120, mode="stream"))


def test_a_router_fault_needs_client_mode():
    with pytest.raises(ConfigError, match="needs the daemon in client mode"):
        parse_schedule("router@1s", run_s=10, client_mode=False)


def test_durations():
    assert parse_duration("30m") == 1800
    assert parse_duration("90s") == 90
    assert parse_duration("250ms") == 0.25
    assert parse_duration("1h") == 3600
    for bad in ("", "30", "m30", "-5s", "1.5.2s", "5 x"):
        with pytest.raises(ConfigError, match="is not a time"):
            parse_duration(bad)


# --- the accounting ---------------------------------------------------------------------------


def _stream(seqs: list[int], t0_ns: int = 10 * NS) -> tuple[array, array, array]:
    """A stream received at 100 Hz by seq: t_ns on the glove's slots, arrival 1 ms later."""
    seq = array("q", seqs)
    t_ns = array("q", [t0_ns + s * PERIOD_NS for s in seqs])
    rx_ns = array("q", [t + 1_000_000 for t in t_ns])
    return seq, t_ns, rx_ns


def _at(seq: int, t0_ns: int = 10 * NS) -> int:
    return t0_ns + seq * PERIOD_NS


def test_a_gap_inside_a_declared_window_is_the_faults():
    seq, t_ns, rx_ns = _stream([*range(0, 100), *range(150, 300)])
    unplug = Injected(Fault("unplug", 1.0, 0.5), _at(100) - 5_000_000, _at(149))
    acc = account(seq, t_ns, rx_ns, {}, [unplug])
    assert [(g.after_seq, g.before_seq, g.lost, g.fault) for g in acc.gaps] == [(99, 150, 50, 0)]
    assert acc.silent == []
    assert acc.lost_by({"glove"}, [unplug]) == 50
    assert acc.lost_by({"transport"}, [unplug]) == 0
    # Recovery: the end of the fault (seq 149's slot) to the first arrival after it.
    assert acc.recovery_s == [pytest.approx((PERIOD_NS + 1_000_000) / NS)]


def test_a_gap_outside_every_window_is_silent():
    seq, t_ns, rx_ns = _stream([*range(0, 100), *range(102, 300)])
    late = Injected(Fault("garbage", 5.0), _at(200), _at(200))
    acc = account(seq, t_ns, rx_ns, {}, [late])
    assert [(g.after_seq, g.before_seq, g.fault) for g in acc.silent] == [(99, 102, None)]


def test_a_gap_that_outlasts_its_window_is_silent():
    # The stall's window closes REPLY_WINDOW_S after it ends; the stream came back 3 s later.
    seq, t_ns, rx_ns = _stream([*range(0, 100), *range(500, 600)])
    stall = Injected(Fault("stall", 1.0, 0.5), _at(100), _at(150))
    assert len(account(seq, t_ns, rx_ns, {}, [stall]).silent) == 1


def test_the_window_opens_just_before_the_fault():
    seq, t_ns, rx_ns = _stream([*range(0, 100), *range(102, 200)])
    start = _at(99) + round(BEFORE_S * NS) - 1  # seq 99 was read just inside the window
    assert not account(seq, t_ns, rx_ns, {}, [Injected(Fault("drop", 1.0), start, start)]).silent
    start += 2
    assert account(seq, t_ns, rx_ns, {}, [Injected(Fault("drop", 1.0), start, start)]).silent


def test_a_cut_subscriber_owns_what_was_in_flight_however_long():
    # On a loaded machine the last records before the subscriber left were 200 ms in flight:
    # the window opens at the last record it had, not BEFORE_S before the leave.
    seq, t_ns, rx_ns = _stream([*range(0, 100), *range(180, 300)])
    leave = _at(120)

    def subscriber(cut_after_ns: int | None) -> Injected:
        fault = Injected(Fault("subscriber", 1.0, 0.5), leave, _at(170))
        fault.cut_after_ns = cut_after_ns
        return fault

    assert account(seq, t_ns, rx_ns, {}, [subscriber(None)]).silent
    acc = account(seq, t_ns, rx_ns, {}, [subscriber(_at(99))])
    assert acc.silent == [] and [g.fault for g in acc.gaps] == [0]
    # only what came after the last record it had: a gap before that is not the cut's
    seq, t_ns, rx_ns = _stream([*range(0, 50), *range(52, 100), *range(180, 300)])
    assert [(g.after_seq, g.before_seq) for g in
            account(seq, t_ns, rx_ns, {}, [subscriber(_at(99))]).silent] == [(49, 52)]  # fmt: skip


def test_an_undeclared_fault_and_a_lossless_one_account_for_nothing():
    seq, t_ns, rx_ns = _stream([*range(0, 100), *range(103, 200)])
    undeclared = Injected(Fault("stall", 1.0, 0.5, declared=False), _at(100), _at(101))
    profile = Injected(Fault("profile", 1.0), _at(100), _at(100))
    for injected in ([undeclared], [profile]):
        assert [g.lost for g in account(seq, t_ns, rx_ns, {}, injected).silent] == [3]


def test_a_profile_rewrite_recovers_when_its_id_arrives():
    seq, t_ns, rx_ns = _stream(list(range(0, 100)))
    rewrite = Injected(Fault("profile", 0.2), _at(20), _at(20), profile_id="soak-1")
    acc = account(seq, t_ns, rx_ns, {"soak-0": rx_ns[0], "soak-1": _at(25)}, [rewrite])
    assert acc.recovery_s == [pytest.approx(5 * PERIOD_NS / NS)]
    # Never seen: no recovery (the report's "streaming again after every fault" fails).
    assert account(seq, t_ns, rx_ns, {}, [rewrite]).recovery_s == [None]


def test_find_gaps():
    seq = array("q", [3, 4, 7, 8, 12])
    assert find_gaps(seq, array("q", [30, 40, 70, 80, 120])) == [(4, 7, 40, 70), (8, 12, 80, 120)]
    assert find_gaps(array("q"), array("q")) == []


def test_recorder_counts_records_and_refuses_repeats_and_junk():
    recorder = SeqRecorder()
    for seq in (5, 6, 8, 8, 7):
        recorder(json.dumps({"seq": seq, "t_ns": seq * 10, "calibration": "soak-0"}).encode())
    recorder(b"not json")
    recorder(json.dumps({"seq": 9}).encode())
    seq, t_ns, _, first = recorder.snapshot()
    assert list(seq) == [5, 6, 8] and list(t_ns) == [50, 60, 80]
    assert recorder.out_of_order == 2 and recorder.undecodable == 2
    assert set(first) == {"soak-0"}
    assert recorder.wait_count(3, 0.0) and not recorder.wait_count(4, 0.0)


# --- the command ------------------------------------------------------------------------------


def _soak(*args: str, timeout: float = 110) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "handeyed", "soak", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--faults", "earthquake@1s"], "--faults: 'earthquake@1s': unknown fault"),
        (["--duration", "soon"], "--duration: 'soon' is not a time"),
        (["--duration", "20s", "--faults", "stall@30s"], "ends after the fault phase"),
        (["--peer", "--faults", "router@1s"], "needs the daemon in client mode"),
        (["--rate", "0"], "--rate: must be positive"),
    ],
)
def test_bad_options_exit_2_with_one_line_before_anything_starts(args, says):
    done = _soak(*args, timeout=30)
    assert done.returncode == 2
    assert done.stdout == ""
    assert done.stderr.count("\n") == 1 and says in done.stderr
    assert done.stderr.startswith("handeyed soak: error: command line: ")


#: One fault of every kind, each window closed before the next starts.
EVERY_KIND = ",".join(
    [
        "garbage@0s/bytes=48",
        "drop@0.5s/bytes=3",
        "stall@1.5s+0.6s",
        "unplug@3s+0.5s",
        "disconnect@5s+0.5s",
        "profile@7.5s",
        "broken_profile@8s",
        "control@8.5s",
        "subscriber@10s+0.5s",
        "router@11.5s+0.5s",
    ]
)


@pytest.mark.slow
def test_a_short_soak_with_every_fault_passes_and_adds_up(tmp_path):
    out = tmp_path / "soak.json"
    done = _soak("--duration", "28s", "--warmup", "2s", "--faults", EVERY_KIND, "--json", str(out))
    assert done.returncode == 0, done.stdout + done.stderr
    assert "soak passed" in done.stdout
    report = json.loads(out.read_text())
    assert report["ok"] and all(c["ok"] for c in report["checks"])
    faults = report["faults"]
    assert {k: v["injected"] for k, v in faults.items()} == {k: 1 for k in KINDS}
    assert all(v["recovered"] == 1 for v in faults.values())
    records = report["records"]
    # Every seq from the first to the last either arrived or is in a gap a fault accounts for.
    assert records["received"] + records["lost"] == records["last_seq"] - records["first_seq"] + 1
    assert records["lost"] == sum(v["lost"] for v in faults.values())
    assert records["silent_gaps"] == []
    # Records the glove side lost are exactly what the daemon says it dropped.
    glove_lost = sum(v["lost"] for k, v in faults.items() if KINDS[k].side == "glove")
    assert glove_lost == report["daemon"]["dropped"]
    # The ones that cannot be missed: an unplug, a port away, a subscriber away, no router.
    for kind in ("unplug", "disconnect", "subscriber", "router"):
        assert faults[kind]["lost"] > 0, kind
    for kind in ("profile", "broken_profile", "control", "garbage"):
        assert faults[kind]["lost"] == 0, kind
    assert faults["unplug"]["recovery_ms_max"] <= 1000
    assert report["daemon"]["reloads"] == 1 and report["daemon"]["reload_failures"] == 1
    assert report["tracebacks"] == [] and report["daemon"]["exit"] == 0


@pytest.mark.slow
def test_a_loss_no_fault_declares_fails_the_soak(tmp_path):
    out = tmp_path / "soak.json"
    # A 1 s stall (twice the reply timeout) loses the polls it leaves unanswered; not declared,
    # their gap has no window to fall in.
    done = _soak("--peer", "--duration", "17s", "--warmup", "1s",
                 "--faults", "stall@0.5s+1s/declared=no", "--json", str(out))  # fmt: skip
    assert done.returncode == 1, done.stdout + done.stderr
    assert "soak FAILED" in done.stdout
    report = json.loads(out.read_text())
    failed = {c["name"] for c in report["checks"] if not c["ok"]}
    assert failed == {
        "every seq gap accounted for by a fault (nothing lost silently)",
        "glove-side losses = the daemon's status.dropped",
    }
    # The daemon counted the stall's loss as dropped: the soak says so (anything lost on the
    # way to the subscriber meanwhile is reported apart, as lost in transport).
    records = report["records"]
    assert records["silent_gaps"]
    assert records["silent_lost_counted_by_daemon"] == report["daemon"]["dropped"] > 0
    assert sum(g["lost"] for g in records["silent_gaps"]) == (
        records["silent_lost_counted_by_daemon"] + records["silent_lost_in_transport"]
    )
    assert "FAIL every seq gap accounted for" in done.stdout


# --- the report's checks ------------------------------------------------------------------------


def _report(**changes):
    """A clean soak of one unplug (50 records lost and counted by the daemon), then ``changes``."""
    import dataclasses

    from handeyed.procstat import Resources
    from handeyed.soak.report import SoakReport

    seq, t_ns, rx_ns = _stream([*range(0, 100), *range(150, 300)])
    unplug = Injected(Fault("unplug", 1.0, 0.5), _at(100) - 5_000_000, _at(149))
    resources = Resources(rss_mb=60.0, shmem_mb=0.0, fds=28, threads=24, cpu_s=1.0, wall_s=0.0)
    report = SoakReport(
        settings={"seconds_run": 3.0, "rate_hz": 100.0, "mode": "poll", "client_mode": True,
                  "faults": "unplug@1s+0.5s"},
        injected=[unplug], accounting=account(seq, t_ns, rx_ns, {}, [unplug]),
        received=len(seq), first_seq=0, last_seq=299, out_of_order=0, undecodable=0,
        status_start={"dropped": 7, "reloads": 0, "reload_failures": 0, "reconnects": 0},
        status_end={"dropped": 57, "reloads": 0, "reload_failures": 0, "reconnects": 0},
        resources_start=resources,
        resources_end=dataclasses.replace(resources, cpu_s=1.3, wall_s=3.0),
        tracebacks=[], daemon_exit=0, faults_planned=1,
    )  # fmt: skip
    for name, value in changes.items():
        if name in ("fds", "threads", "rss_mb", "shmem_mb"):
            end = dataclasses.replace(report.resources_end, **{name: value})
            report = dataclasses.replace(report, resources_end=end)
        else:
            report = dataclasses.replace(report, **{name: value})
    return report


def test_a_clean_report_passes_every_check():
    report = _report()
    assert report.ok, [c for c in report.checks if not c.ok]
    assert report.per_kind()["unplug"]["lost"] == 50
    data = report.as_json()
    assert data["ok"] and data["daemon"]["dropped"] == 50
    assert data["resources"]["cpu_percent"] == pytest.approx(10.0)
    assert "soak passed" in report.table()


@pytest.mark.parametrize(
    ("changes", "fails"),
    [
        ({"status_end": {"dropped": 50}}, "glove-side losses = the daemon's status.dropped"),
        ({"fds": 29}, "no fd growth"),
        ({"threads": 25}, "no thread growth"),
        ({"rss_mb": 68.5}, "private RSS growth ≤ 8 MB"),
        ({"tracebacks": ["ValueError: boom"]}, "no traceback in the daemon's log"),
        ({"daemon_exit": 1}, "the daemon stopped cleanly (exit 0)"),
        ({"faults_planned": 2}, "every fault injected"),
        ({"out_of_order": 1}, "no record twice, out of order or undecodable"),
        ({"problems": ["the daemon exited before stall@3s+1s"]},
         "bad requests refused cleanly, every part came back"),
    ],
)  # fmt: skip
def test_each_check_fails_on_its_own(changes, fails):
    report = _report(**changes)
    assert [c.name for c in report.checks if not c.ok] == [fails]
    assert "soak FAILED" in report.table() and f"FAIL {fails}" in report.table()


def test_shared_memory_mapped_in_is_not_growth():
    assert _report(rss_mb=77.0, shmem_mb=17.0).ok


def test_a_slow_unplug_recovery_fails():
    report = _report()
    report.accounting.recovery_s[0] = 1.2
    assert [c.name for c in report.checks if not c.ok] == ["unplug → streaming ≤ 1 s after replug"]


def test_tracebacks_in_a_log_are_found_with_their_exception(tmp_path):
    from handeyed.soak.runner import tracebacks

    log = tmp_path / "daemon.log"
    log.write_text(
        "2026-12-15 INFO handeyed.daemon: streaming\n"
        "Traceback (most recent call last):\n"
        '  File "x.py", line 1, in <module>\n'
        "    boom()\n"
        "RuntimeError: the loop died\n"
        "2026-12-15 INFO handeyed.daemon: glove link: closed\n"
    )
    assert tracebacks(log) == ["RuntimeError: the loop died"]
    log.write_text("2026-12-15 INFO handeyed.daemon: nothing wrong\n")
    assert tracebacks(log) == []
