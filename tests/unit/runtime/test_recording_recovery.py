"""Reading recordings whose writer stopped early, and files that are no recording."""

from __future__ import annotations

from pathlib import Path

import pytest

from placemate.app.cli import main
from placemate.runtime.messages import Header, Utterance, encode
from placemate.runtime.recording import Recorder, RecordingError, load

pytestmark = pytest.mark.timeout(60)

NS = "placemate/test"


def _write(path: Path, n: int, finish: bool = True) -> list[bytes]:
    payloads = [encode(Utterance(f"utterance {i} " + "x" * 300, 0.9, 1.0, 2.0), Header(1000.0 + i, "speech", i))
                for i in range(n)]
    with open(path, "wb") as out:
        rec = Recorder(out, NS)
        for i, p in enumerate(payloads):
            rec.add(f"{NS}/speech/utterance", p, log_time=1_000_000_000 * (1000 + i))
        if finish:
            rec.finish()
    return payloads


def test_a_whole_recording_reads_complete(tmp_path: Path) -> None:
    payloads = _write(tmp_path / "a.mcap", 50)
    recording = load(tmp_path / "a.mcap")
    assert recording.complete and [m[2] for m in recording.messages] == payloads


def test_a_recording_cut_anywhere_recovers_its_complete_chunks(tmp_path: Path) -> None:
    payloads = _write(tmp_path / "whole.mcap", 2000, finish=False)  # the writer never finished
    data = (tmp_path / "whole.mcap").read_bytes()
    unfinished = load(tmp_path / "whole.mcap")
    assert not unfinished.complete and 0 < len(unfinished.messages) < len(payloads)
    assert "recovered" in unfinished.note()
    recovered = []
    for cut in (len(data) - 1, len(data) * 2 // 3, len(data) // 2 + 7):
        path = tmp_path / f"cut{cut}.mcap"
        path.write_bytes(data[:cut])
        r = load(path)
        assert [m[2] for m in r.messages] == payloads[:len(r.messages)]  # a prefix, byte for byte
        recovered.append(len(r.messages))
    assert recovered[0] >= recovered[1] >= recovered[2] > 0


@pytest.mark.parametrize(("content", "why"), [(b"hello, not a recording\n" * 10, "not an MCAP file"),
                                               (b"", "not an MCAP file"),
                                               (None, "cut off before its first chunk")])
def test_no_recording_is_a_clear_error_and_no_output(tmp_path: Path, content: bytes | None, why: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.mcap"
    if content is None:
        _write(tmp_path / "whole.mcap", 3)
        content = (tmp_path / "whole.mcap").read_bytes()[:40]  # the magic and part of the header
    bad.write_bytes(content)
    with pytest.raises(RecordingError, match=why):
        load(bad)
    for args in (["export", str(bad), str(tmp_path / "out.mcap"), "--foxglove"],
                 ["export", str(bad), str(tmp_path / "out.jsonl")]):
        assert main(args) == 2
        assert why in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("out")) == []


def test_export_says_how_many_messages_it_recovered(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _write(tmp_path / "killed.mcap", 2000, finish=False)
    assert main(["export", str(tmp_path / "killed.mcap"), str(tmp_path / "out.jsonl")]) == 0
    err = capsys.readouterr().err
    n = len((tmp_path / "out.jsonl").read_text().splitlines())
    assert f"{n} messages recovered" in err and 0 < n < 2000


def test_record_refuses_a_target_it_cannot_write(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        for target, why in ((tmp_path / "missing" / "x.mcap", "no such folder"), (tmp_path, "is a folder")):
            assert main(["record", str(target), "--duration", "1"]) == 2
            assert why in capsys.readouterr().err
        import os

        if os.geteuid() != 0:  # root writes anywhere: the read-only mount in the integration test checks it
            assert main(["record", str(folder / "x.mcap"), "--duration", "1"]) == 2
            assert "not writable" in capsys.readouterr().err
    finally:
        folder.chmod(0o700)


def test_without_the_foxglove_extra_export_says_what_to_install(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    import sys

    from placemate.runtime.config import load_deploy
    from placemate.runtime.recording import foxglove_view

    _write(tmp_path / "a.mcap", 3)
    monkeypatch.setitem(sys.modules, "placemate.runtime.foxglove_channels", None)  # as if not installed
    assert foxglove_view(load_deploy("sim"), None) is None
    assert main(["export", str(tmp_path / "a.mcap"), str(tmp_path / "out.mcap"), "--foxglove"]) == 2
    assert "pip install 'placemate[foxglove]'" in capsys.readouterr().err
    assert not (tmp_path / "out.mcap").exists()
