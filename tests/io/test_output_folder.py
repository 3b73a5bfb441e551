"""uavpose.io.output_folder: an output folder never destroys an input or an earlier result, is
swapped in whole, is refused to a second writer, and leaves nothing behind a killed run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from uavpose.errors import InputError
from uavpose.io.output_folder import MARKER, check_output_path, final_name, output_folder


def _write(out: Path, text: str, overwrite: bool = False, inputs=()) -> None:
    with output_folder(out, inputs, overwrite) as tmp:
        (tmp / "result.txt").write_text(text)


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_a_new_folder_gets_the_marker_and_nothing_is_left_beside_it(tmp_path):
    _write(tmp_path / "out", "one")
    assert (tmp_path / "out/result.txt").read_text() == "one"
    assert (tmp_path / "out" / MARKER).is_file()
    assert _hidden(tmp_path) == []


def test_an_existing_folder_needs_overwrite_and_is_then_replaced_whole(tmp_path):
    _write(tmp_path / "out", "one")
    (tmp_path / "out/extra.txt").write_text("from the first run")
    with pytest.raises(InputError, match="exists already.*--overwrite"):
        _write(tmp_path / "out", "two")
    assert (tmp_path / "out/result.txt").read_text() == "one"
    _write(tmp_path / "out", "two", overwrite=True)
    assert (tmp_path / "out/result.txt").read_text() == "two"
    assert not (tmp_path / "out/extra.txt").exists()  # the whole folder is the new run
    assert _hidden(tmp_path) == []


def test_overwrite_never_replaces_a_folder_uavpose_did_not_write(tmp_path):
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "chapter1.tex").write_text("precious")
    with pytest.raises(InputError, match=f"{mine}: not a folder uavpose wrote"):
        _write(mine, "x", overwrite=True)
    assert (mine / "chapter1.tex").read_text() == "precious"
    assert sorted(p.name for p in mine.iterdir()) == ["chapter1.tex"]


def test_an_empty_folder_is_used_without_overwrite(tmp_path):
    (tmp_path / "out").mkdir()
    _write(tmp_path / "out", "one")
    assert (tmp_path / "out/result.txt").read_text() == "one"


@pytest.mark.parametrize("where", ["same", "inside", "above"])
def test_the_output_may_not_be_inside_or_above_an_input(tmp_path, where):
    rec = tmp_path / "rec"
    (rec / "mav0/imu0").mkdir(parents=True)
    (rec / "mav0/imu0/data.csv").write_text("the recording")
    out = {"same": rec, "inside": rec / "mav0/imu0", "above": tmp_path}[where]
    with pytest.raises(InputError, match="input"):
        _write(out, "x", overwrite=True, inputs=(rec,))
    assert (rec / "mav0/imu0/data.csv").read_text() == "the recording"


def test_a_file_input_inside_the_output_is_refused(tmp_path):
    (tmp_path / "out").mkdir()
    vo = tmp_path / "out/vo.tum"
    vo.write_text("0 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="holds the input"):
        check_output_path(tmp_path / "out", (None, vo), overwrite=True)


def test_the_output_under_a_file_or_in_an_unwritable_folder_is_refused_before_work(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="is a file"):
        check_output_path(tmp_path / "file/out")
    with pytest.raises(InputError, match="exists and is not a folder"):
        check_output_path(tmp_path / "file")
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        with pytest.raises(InputError, match="not writable"):
            check_output_path(ro / "out")


def test_a_failure_while_writing_leaves_the_old_folder_and_no_temporary(tmp_path):
    _write(tmp_path / "out", "one")
    with pytest.raises(RuntimeError):
        with output_folder(tmp_path / "out", overwrite=True) as tmp:
            (tmp / "result.txt").write_text("half")
            raise RuntimeError("cut")
    assert (tmp_path / "out/result.txt").read_text() == "one"
    assert _hidden(tmp_path) == []


def test_a_second_writer_is_refused_while_the_first_holds_the_folder(tmp_path):
    with output_folder(tmp_path / "out") as tmp:
        (tmp / "result.txt").write_text("first")
        with pytest.raises(InputError, match="another uavpose is writing"):
            _write(tmp_path / "out", "second", overwrite=True)
    assert (tmp_path / "out/result.txt").read_text() == "first"


def test_leftovers_of_a_killed_run_are_removed_and_a_cut_swap_undone_by_the_next(tmp_path):
    out = tmp_path / "out"
    _write(out, "one")
    (tmp_path / ".out.uavpose-abc.tmp").mkdir()  # a run killed while writing
    (tmp_path / ".out.uavpose-abc.tmp/states.csv").write_text("19 MB of states")
    old = tmp_path / ".out.uavpose-def.old"  # a run killed between the two renames
    old.mkdir()
    os.replace(out, old / "x")
    (tmp_path / ".out.uavpose-lock").write_text("")  # a lock whose holder was killed
    with pytest.raises(InputError, match="exists already"):
        _write(out, "two")  # the earlier result is found again, and kept
    assert (out / "result.txt").read_text() == "one"
    assert _hidden(tmp_path) == []


def test_final_name_sees_through_the_temporary_name(tmp_path):
    with output_folder(tmp_path / "my-run") as tmp:
        assert tmp.name != "my-run" and final_name(tmp) == "my-run"
    assert final_name(tmp_path / "my-run") == "my-run"


_HOLDER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from uavpose.cli import _terminate
    import signal
    signal.signal(signal.SIGTERM, _terminate)
    from uavpose.io.output_folder import output_folder
    with output_folder(Path(sys.argv[1]), overwrite=True) as tmp:
        (tmp / "result.txt").write_text("new, half written")
        print("writing", flush=True)
        time.sleep(60)
""")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_a_signal_mid_write_leaves_the_old_folder_and_the_next_run_cleans_up(tmp_path, sig):
    out = tmp_path / "out"
    _write(out, "old")
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "writing"
        with pytest.raises(InputError, match="another uavpose is writing"):
            _write(out, "concurrent", overwrite=True)
        proc.send_signal(sig)
        proc.wait(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode != 0
    assert (out / "result.txt").read_text() == "old"
    if sig != signal.SIGKILL:
        assert _hidden(tmp_path) == []  # removed by the interrupted run itself
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:  # the kernel drops a killed process's lock at once; be patient
        try:
            _write(out, "next", overwrite=True)
            break
        except InputError:
            time.sleep(0.05)
    assert (out / "result.txt").read_text() == "next"
    assert _hidden(tmp_path) == []


def test_a_tilde_is_taken_literally_by_the_checks_as_by_the_writes(tmp_path, monkeypatch):
    """A quoted ``~/out`` is the folder ``./~/out`` for the writes; the checks must see the same
    folder, not the home directory's."""
    home, work = tmp_path / "home", tmp_path / "work"
    home.mkdir()
    work.mkdir()
    (home / "out").mkdir()
    (home / "out" / "mine.txt").write_text("keep")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(work)
    with output_folder("~/out", [], overwrite=False) as tmp:
        (tmp / "a.txt").write_text("new")
    assert (work / "~" / "out" / "a.txt").read_text() == "new"
    assert (home / "out" / "mine.txt").read_text() == "keep" and not (home / "out" / "a.txt").exists()
