"""``dexroll dataset info|validate``: output, exit codes, one-line errors."""

from __future__ import annotations

import json

import pytest

from dexroll.cli import main


def test_info_lists_topics_rates_and_metadata(make_run, tmp_path, capsys):
    path = make_run(tmp_path / "r.mcap", duration=0.5)
    assert main(["dataset", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "/hand/joint_states" in out and "500.0" in out and "dexroll.hand" in out
    assert main(["dataset", "info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["topics"]["/tactile/wrench"]["messages"] == 250
    assert info["topics"]["/object/pose"]["rate_hz"] == pytest.approx(100.0)
    assert info["metadata"]["dexroll.object"] == {"shape": "sphere", "radius": 0.03}
    assert info["complete"] and info["duration"] == pytest.approx(0.498)


def test_validate_exit_codes(make_run, tmp_path, capsys):
    good = make_run(tmp_path / "r.mcap", duration=0.5)
    assert main(["dataset", "validate", str(good)]) == 0
    assert "valid (0 errors" in capsys.readouterr().out
    cut = tmp_path / "cut.mcap"
    raw = good.read_bytes()
    cut.write_bytes(raw[: len(raw) // 2])
    assert main(["dataset", "validate", str(cut)]) == 1
    out = capsys.readouterr().out
    assert "error: file truncated" in out and "INVALID" in out
    assert main(["dataset", "info", str(cut)]) == 0
    assert "INCOMPLETE" in capsys.readouterr().out


@pytest.mark.parametrize("content,message", [(None, "no such file"),
                                              (b"not mcap", "not an MCAP file")])
def test_unreadable_file_is_exit_2_one_line(tmp_path, capsys, content, message):
    path = tmp_path / "x.mcap"
    if content is not None:
        path.write_bytes(content)
    for sub in ("validate", "info"):
        assert main(["dataset", sub, str(path)]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
