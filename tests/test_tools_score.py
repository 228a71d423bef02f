"""tools/score.py: MAE of estimates against ground truth, hidden by the truth's tip visibility."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import score  # noqa: E402

FINGERS = score.FINGERS


def pose(value, thumb=None):
    a = {f: dict.fromkeys(score.JOINTS[f], float(value)) for f in FINGERS}
    if thumb is not None:
        a["thumb"] = dict.fromkeys(score.JOINTS["thumb"], float(thumb))
    return a


def write(path, objs):
    path.write_text("".join(json.dumps(o) + "\n" for o in objs))
    return path


def test_hidden_and_all_mae_and_sources(tmp_path, capsys):
    vis = {f: 1.0 for f in FINGERS} | {"ring": 0.2}
    truth = [{"seq": i, "angles_deg": pose(10), "tip_visible_fraction": vis} for i in range(3)]
    est = [{"seq": i, "hand_present": True, "angles_deg": pose(10, thumb=14) | {"ring": pose(16)["ring"]},
            "fingers": {f: {"source": "table" if f == "ring" else "ik"} for f in FINGERS}} for i in range(3)]
    est.append({"seq": 9, "angles_deg": pose(0)})  # no truth for it
    r = score.score(est, truth)
    assert r["frames"] == 3 and r["unmatched"] == 1 and r["hidden_finger_frames"] == 3
    assert r["hidden_mae_deg"] == pytest.approx(6.0)
    assert r["all_mae_deg"] == pytest.approx((4 + 6) / 5)
    assert r["hidden_sources"] == {"table": 3} and r["fingers"]["index"]["hidden"] is None
    e, t = write(tmp_path / "e.jsonl", est), write(tmp_path / "t.jsonl", truth)
    assert score.main([str(e), str(t)]) == 0
    assert "MAE hidden 6.0 deg" in capsys.readouterr().out


def test_no_hand_frames_are_counted_not_scored():
    truth = [{"seq": 0, "angles_deg": pose(10)}, {"seq": 1, "angles_deg": pose(10)}]
    est = [{"seq": 0, "hand_present": False, "angles_deg": pose(50)}, {"seq": 1, "angles_deg": pose(12)}]
    r = score.score(est, truth)
    assert r["no_hand"] == 1 and r["frames"] == 1 and r["all_mae_deg"] == pytest.approx(2.0)
    with pytest.raises(score.ScoreError, match="no estimate matched"):
        score.score(est[:1], truth)


def test_bad_files_exit_2_naming_file_and_line(tmp_path, capsys):
    good = write(tmp_path / "t.jsonl", [{"seq": 0, "angles_deg": pose(1)}])
    bad = tmp_path / "e.jsonl"
    bad.write_text('{"seq": 0, "angles_deg": {}}\n{oops\n')
    assert score.main([str(bad), str(good)]) == 2
    assert "e.jsonl:2" in capsys.readouterr().err
    assert score.main([str(tmp_path / "missing.jsonl"), str(good)]) == 2
    assert "no such file" in capsys.readouterr().err
    bad.write_text('{"seq": 0, "angles_deg": {"thumb": {}}}\n')
    assert score.main([str(bad), str(good)]) == 2
    assert "angles_deg is incomplete" in capsys.readouterr().err


def test_groups_by_a_truth_key(tmp_path, capsys):
    truth = [{"seq": i, "set": "fist" if i < 2 else "ball", "angles_deg": pose(10)} for i in range(4)]
    est = [{"seq": i, "angles_deg": pose(10 + (4 if i < 2 else 2))} for i in range(4)]
    e, t = write(tmp_path / "e.jsonl", est), write(tmp_path / "t.jsonl", truth)
    assert score.main([str(e), str(t), "--by", "set"]) == 0
    out = capsys.readouterr().out
    assert "set ball: 2 frames, MAE hidden - deg, all 2.0 deg" in out and "set fist: 2 frames" in out
    assert score.main([str(e), str(t), "--by", "set", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["groups"]["fist"]["all_mae_deg"] == pytest.approx(4.0) and r["all_mae_deg"] == pytest.approx(3.0)


def test_render_stills_then_score_end_to_end(tmp_path, capsys):
    import render_stills

    from glovedrv.cli.main import main as glovedrv

    out = tmp_path / "stills"
    assert render_stills.main([str(out), "--per-set", "1", "--seed", "3"]) == 0
    truth = [json.loads(line) for line in (out / "truth.jsonl").read_text().splitlines()]
    assert sorted(t["set"] for t in truth) == ["ball", "fist", "random", "scissors"]
    assert sorted(p.name for p in out.glob("*.png")) == [f"{i:06d}.png" for i in range(4)]
    capsys.readouterr()
    assert glovedrv(["estimate", str(out), "--json"]) == 0
    (tmp_path / "e.jsonl").write_text(capsys.readouterr().out)
    assert score.main([str(tmp_path / "e.jsonl"), str(out / "truth.jsonl"), "--by", "set", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["frames"] == 4 and set(r["groups"]) == {"ball", "fist", "random", "scissors"}
    assert 0 < r["all_mae_deg"] < 30  # a rough sanity bound: a broken pipeline reads 40-90 deg off
