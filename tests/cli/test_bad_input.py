"""A user's mistakes on the command line get one line that says what is wrong and a
non-zero exit, before any long work starts: never a traceback, never a silent success."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from coordinator.cli.app import app
from recorder.reader import NotMcapError, read_envelopes, scan
from recorder.replay import verify_events
from tests.cli_runs import GOLDEN_LOAD as GOLDEN
from tests.cli_runs import run_cli as _run

runner = CliRunner()


@pytest.fixture()
def files(tmp_path: Path) -> dict[str, Path]:
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording\n")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(GOLDEN.read_bytes()[: GOLDEN.stat().st_size // 2])
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    import cv2
    import numpy as np

    cv2.imwrite(str(tmp_path / "tiny.png"), np.zeros((1, 1), np.uint8))
    return {"text": text, "empty": empty, "cut": cut, "dir": tmp_path, "file": a_file,
            "missing": tmp_path / "nope.mcap"}


@pytest.mark.parametrize("command", [["inspect"], ["replay", "--verify"], ["recover", "-o"],
                                     ["view", "-o"]])
@pytest.mark.parametrize(("which", "message"), [
    ("text", "is not an MCAP recording"),
    ("empty", "is not an MCAP recording (it is empty)"),
    ("dir", "is a directory, not a recording"),
    ("missing", "no such file"),
])
def test_a_file_that_is_not_a_recording_is_refused(
        files: dict[str, Path], tmp_path: Path, command: list[str], which: str,
        message: str) -> None:
    args = [command[0], str(files[which]), *command[1:]]
    if command[-1] == "-o":
        args.append(str(tmp_path / ("out.rrd" if command[0] == "view" else "out.mcap")))
    code, err = _run(*args)
    assert code == 2 and message in err, err


def _foreign_mcap(path: Path) -> Path:
    """A valid MCAP file that another tool wrote: its messages are not jisa events."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="another tool")
        sid = w.register_schema(name="std_msgs/String", encoding="ros2msg", data=b"string data")
        cid = w.register_channel(topic="/chatter", message_encoding="cdr", schema_id=sid)
        w.add_message(channel_id=cid, log_time=1, data=b"\x00\x01\x00\x00hello", publish_time=1)
        w.finish()
    return path


@pytest.mark.parametrize("command", [["inspect"], ["replay", "--verify"],
                                     ["replay", "--publish", "--rate", "0"], ["view", "-o"]])
def test_an_mcap_file_of_another_tool_is_refused(tmp_path: Path, command: list[str]) -> None:
    args = [command[0], str(_foreign_mcap(tmp_path / "ros.mcap")), *command[1:]]
    if command[-1] == "-o":
        args.append(str(tmp_path / "out.rrd"))
    code, err = _run(*args)
    assert code == 2 and ("unreadable event" in err or "an event cannot be read" in err), err
    assert not (tmp_path / "out.rrd").exists()


def test_scan_refuses_a_file_that_is_not_mcap(files: dict[str, Path]) -> None:
    with pytest.raises(NotMcapError):
        scan(files["text"])
    assert not scan(files["cut"]).complete  # a cut recording is read, not refused


def test_a_cut_recording_is_read_with_a_note(files: dict[str, Path], tmp_path: Path) -> None:
    code, err = _run("inspect", str(files["cut"]))
    assert code == 0 and "ends early" in err and "jisa recover" in err
    code, err = _run("inspect", str(GOLDEN))
    assert code == 0 and "ends early" not in err


@pytest.mark.parametrize(("args", "message"), [
    (["launch", "--rate", "-1"], "--rate must be >= 0"),
    (["launch", "--sim-seconds", "0"], "--sim-seconds must be > 0"),
    (["launch", "--scenario", "load", "--out", "{file}"], "exists and is not a directory"),
    (["launch", "--scenario", "load", "--out", "{file}/sub"], "cannot write there"),
    (["inspect", str(GOLDEN), "--out", "{file}"], "exists and is not a directory"),
    (["inspect", str(GOLDEN), "--at", "-1"], "--at must be >= 0"),
    (["replay", str(GOLDEN), "--verify", "--json", "{dir}"], "is a directory"),
    (["replay", str(GOLDEN), "--verify", "--agent", "nobody"], "no agent 'nobody'"),
    (["view", str(GOLDEN), "-o", "{dir}/no/such/dir.rrd"], "no such directory"),
    (["recover", str(GOLDEN), "-o", "{dir}"], "is a directory"),
    (["record", "--session", "s", "--out", "{dir}/r.mcap", "--metadata", "{dir}/nope.json"],
     "--metadata"),
    (["bench", "bus", "--rtt-samples", "-1"], "--rtt-samples >= 0"),
    (["bench", "bus", "--out", "{file}"], "exists and is not a directory"),
    (["bench", "bus", "--json", "{dir}"], "is a directory"),
    (["puzzle", "solve", "skimage:astronaut", "--json", "{dir}"], "is a directory"),
    (["bench", "puzzle", "--skimage", "--json", "{file}/x.json"], "no such directory"),
    (["bench", "puzzle", "skimage:chelsea", "--mode", "sc", "--policy", "psychic"],
     "--policy must be expected_cost or entropy"),
    (["bench", "puzzle", "skimage:chelsea", "--policy", "entropy", "--ask-cost", "1"],
     "--ask-cost applies to --policy expected_cost"),
    (["bench", "puzzle", "skimage:chelsea", "--threshold", "2"],
     "--threshold applies to --policy entropy"),
    (["agent", "echo", "--id", "a", "--session", "s", "--connect", "host:7447"],
     "is not a Zenoh endpoint"),
    (["view", "--live", "s", "--connect", "garbage", "-o", "{dir}/l.rrd"],
     "is not a Zenoh endpoint"),
    (["launch", "--router", "host-a:7447"], "is not a Zenoh endpoint"),
    (["router", "--listen", "7447"], "is not a Zenoh endpoint"),
    (["router", "--listen", "tcp/nohost"], "cannot listen on tcp/nohost"),
    (["record", "--session", "a/b", "--out", "{dir}/r.mcap"], "--session: session id"),
    (["replay", str(GOLDEN), "--publish", "--session", "x y"], "--session: session id"),
    (["view", "--live", "a/b", "-o", "{dir}/l.rrd"], "--live: session id"),
    (["console", "--session", "s", "--port", "70000"], "--port must be 0-65535"),
    (["agent", "echo", "--id", "a", "--session", "s", "--heartbeat-s", "0"],
     "--heartbeat-s must be > 0"),
    (["launch", "--scenario", "slam", "--image", "skimage:chelsea"], "has no puzzle agents"),
    (["launch", "--scenario", "puzzle", "--image", "{dir}/nope.png"], "no such file"),
    (["launch", "--scenario", "puzzle", "--image", "{file}"], "not an image"),
    (["launch", "--scenario", "puzzle", "--image", "skimage:nope"], "unknown scikit-image"),
    (["launch", "--scenario", "puzzle", "--agents", "0"], "--agents must be at least 1"),
    (["launch", "--scenario", "puzzle", "--agents", "1", "--image", "skimage:chelsea",
      "--image", "skimage:coffee"], "2 images for 1 puzzle agent"),
    (["launch", "--scenario", "puzzle", "--mode", "manual"], "--mode must be one of"),
    (["launch", "--mode", "sc"], "the full scenario runs its puzzles in jisa mode"),
    # the solver's own message: not blown up into a puzzle
    (["launch", "--scenario", "puzzle", "--image", "{dir}/tiny.png"],
     "at least 2x2 pieces are needed"),
    (["launch", "--scenario", "puzzle", "--seed", "1" * 60], "give a shorter one with"),
])
def test_bad_arguments_fail_before_the_work(files: dict[str, Path], args: list[str],
                                            message: str) -> None:
    args = [a.format(file=files["file"], dir=files["dir"]) for a in args]
    code, err = _run(*args)
    assert code == 2 and message in err, err
    assert "Traceback" not in err


def test_recover_reports_the_cut_and_keeps_what_was_before(files: dict[str, Path],
                                                           tmp_path: Path) -> None:
    out = tmp_path / "fixed.mcap"
    res = runner.invoke(app, ["recover", str(files["cut"]), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "ended early" in res.stdout and "EndOfFile: )" not in res.stdout
    assert scan(out).complete and 0 < len(read_envelopes(out)) < len(read_envelopes(GOLDEN))


def test_console_on_a_port_in_use_is_refused() -> None:
    import socket

    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        code, err = _run("console", "--session", "s", "--port", str(port))
    assert code == 2 and f"cannot serve the console on 127.0.0.1:{port}" in err, err


def test_launch_list_names_the_default_in_aligned_columns() -> None:
    res = runner.invoke(app, ["launch", "--list"])
    assert res.exit_code == 0
    lines = res.stdout.splitlines()
    starts = {len(line) - len(line.split(None, 1)[1]) for line in lines}
    assert len(starts) == 1, lines  # every description starts in the same column
    assert any(line.startswith("full ") and line.endswith("(default)") for line in lines)


def test_a_recording_cut_mid_step_is_no_divergence() -> None:
    """A recording whose recorder died mid-step lacks the end of that step's outputs and
    the agent's bye: replay produces those outputs, but there is nothing to compare."""
    events = read_envelopes(GOLDEN)
    load1 = sorted((e for e in events if e.source == "load1"), key=lambda e: e.seq)
    assert load1[-1].kind == "agent.bye" and load1[-2].kind == load1[-3].kind == "load.sample"
    assert not load1[-2].causes  # the last two samples came out of one step
    cut = [e for e in events if e.id not in {load1[-1].id, load1[-2].id}]
    report = verify_events(cut, only={"load1"})
    assert report.ok, [d.describe() for d in report.divergences]
    assert "not in the file" in report.agents[0].note
    # With its bye recorded, a missing output is a divergence.
    cut = [e for e in events if e.id != load1[-2].id]
    report = verify_events(cut, only={"load1"})
    assert not report.ok


def test_replay_verify_of_a_cut_recording_passes_with_a_note(files: dict[str, Path],
                                                             tmp_path: Path) -> None:
    shutil.copy(files["cut"], tmp_path / "copy.mcap")
    res = runner.invoke(app, ["replay", str(tmp_path / "copy.mcap"), "--verify"])
    assert "ends early" in res.stderr
    assert res.exit_code == 0, res.output


def test_an_output_whose_directory_the_command_makes_is_not_refused(tmp_path: Path) -> None:
    from coordinator.cli.paths import unwritable

    new = tmp_path / "new" / "r.mcap"
    assert unwritable(new, "--out") is not None  # its directory is not there
    assert unwritable(new, "--out", make_parent=True) is None
    assert new.parent.is_dir() and not new.exists()  # probed, not left behind


@pytest.mark.parametrize("sink", [["-o", "{dir}/live.rrd"], ["--foxglove", "--foxglove-port",
                                                             "0"]])
def test_a_live_view_of_an_unreachable_bus_says_so_in_one_line(files: dict[str, Path],
                                                               sink: list[str]) -> None:
    from coordinator.session.processes import free_port

    where = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    code, err = _run("view", "--live", "s", *(a.format(dir=files["dir"]) for a in sink),
                     "--mode", "client", "--connect", where)
    assert code == 2 and f"error: cannot open the bus at {where}" in err, err
    assert "Traceback" not in err
