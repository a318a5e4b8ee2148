"""The monitor's state dir: files written whole by one thread, the newest text wins, failures reported."""

from __future__ import annotations

from services.monitoring.state_dir import StateDir


def test_newest_text_of_each_file_is_written_whole(tmp_path):
    files = StateDir(tmp_path)
    a, b = tmp_path / "a.state.json", tmp_path / "b.state.json"
    for i in range(200):
        files.write(a, f'{{"i": {i}}}')
        files.write(b, "x" * i)
    assert files.flush(timeout=30)
    assert a.read_text() == '{"i": 199}'
    assert b.read_text() == "x" * 199
    outcomes = files.outcomes()
    assert outcomes and all(error is None for _, error in outcomes)
    assert {path for path, _ in outcomes} == {a, b}
    assert files.outcomes() == []  # each outcome is collected once
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.state.json", "b.state.json"]  # no .tmp left
    files.close(timeout=30)


def test_read_sees_a_text_still_queued(tmp_path):
    files = StateDir(tmp_path)
    path = tmp_path / "g.state.json"
    path.write_text("old")
    assert files.read(path) == "old"
    assert files.read(tmp_path / "missing.state.json") is None
    # While the lock is held (it is reentrant) the writer thread cannot take the queued text.
    with files._lock:
        files.write(path, "new")
        assert files.read(path) == "new"
        assert path.read_text() == "old"
    assert files.flush(timeout=30)
    assert path.read_text() == "new"
    files.close(timeout=30)


def test_a_failed_write_is_reported_and_leaves_no_temporary_file(tmp_path):
    files = StateDir(tmp_path)
    missing = tmp_path / "gone" / "g.state.json"  # its directory does not exist
    good = tmp_path / "g.state.json"
    files.write(missing, "{}")
    files.write(good, "{}")
    assert files.flush(timeout=30)
    outcomes = dict(files.outcomes())
    assert isinstance(outcomes[missing], FileNotFoundError)
    assert outcomes[good] is None
    assert list(tmp_path.iterdir()) == [good]
    files.close(timeout=30)


def test_close_writes_what_is_queued_and_refuses_more(tmp_path):
    files = StateDir(tmp_path)
    path = tmp_path / "g.state.json"
    files.write(path, "last")
    assert files.close(timeout=30)
    assert path.read_text() == "last"
    try:
        files.write(path, "after")
    except RuntimeError:
        pass
    else:
        raise AssertionError("a write after close was accepted")
    assert path.read_text() == "last"


def test_settle_says_a_failure_once_then_the_recovery(tmp_path):
    files = StateDir(tmp_path)
    missing = tmp_path / "gone" / "g.state.json"
    for _ in range(3):
        files.write(missing, "{}")
        assert files.flush(timeout=30)
    lines = files.settle()
    assert files.failures == 3
    assert len(lines) == 1 and lines[0].startswith(f"state not saved: cannot write {missing}")
    assert files.error is not None and files.error in lines[0]
    files.write(tmp_path / "g.state.json", "{}")
    assert files.flush(timeout=30)
    assert files.settle() == [f"state saved again ({tmp_path / 'g.state.json'}) after 3 failed writes"]
    assert files.error is None and files.failures == 3
    assert files.settle() == []
    files.close(timeout=30)
