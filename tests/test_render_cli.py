"""``glovedrv render``: files written, truth JSON, one-line errors with exit status 2."""

from __future__ import annotations

import json

import cv2
import numpy as np
import yaml

from glovedrv.cli.main import main

POSE = {"hand": "right", "angles_deg": {"index": {"mp_flex": 20, "pip": 30}},
        "wrist": {"position_mm": [0, 0, 360], "rotation_deg": [0, 10, 0]}}


def test_render_pose_writes_frame_mask_truth(tmp_path, capsys):
    pose = tmp_path / "pose.yaml"
    pose.write_text(yaml.safe_dump(POSE))
    out, truth = tmp_path / "f.png", tmp_path / "t.json"
    assert main(["render", "--pose", str(pose), "--out", str(out), "--truth", str(truth), "--noise", "2"]) == 0
    img, mask = cv2.imread(str(out)), cv2.imread(str(tmp_path / "f.mask.png"), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (480, 640, 3) and mask.shape == (480, 640)
    t = json.loads(truth.read_text())
    assert t["frame"] == "f.png" and t["angles_deg"]["index"]["pip"] == 30
    assert t["angles_deg"]["index"]["dip"] == 20  # from the synergy
    assert t["mask_area_px"] == np.count_nonzero(mask)


def test_render_motion_writes_sequence(tmp_path):
    out = tmp_path / "seq"
    assert main(["render", "--motion", "open_to_fist", "--out", str(out), "--frames", "4", "--scale", "0.25"]) == 0
    lines = (out / "truth.jsonl").read_text().splitlines()
    assert len(lines) == 4
    assert [json.loads(x)["seq"] for x in lines] == [0, 1, 2, 3]
    assert (out / "000003.png").exists() and (out / "000003.mask.png").exists()


def test_bad_input_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"angles_deg": {"index": {"pipp": 3}}}))
    cases = [
        ["render", "--pose", str(bad), "--out", str(tmp_path / "x.png")],
        ["render", "--pose", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "x.png")],
        ["render", "--motion", "no_such", "--out", str(tmp_path / "d")],
        ["render", "--motion", "demo", "--out", str(tmp_path / "d"), "--brightness", "-1"],
        ["render", "--motion", "demo", "--out", str(tmp_path / "d"), "--profile", "nobody"],
    ]
    for argv in cases:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("glovedrv render:") and "\n" not in err, err
    assert "index.pipp" in _err_of(["render", "--pose", str(bad), "--out", str(tmp_path / "x.png")], capsys)


def _err_of(argv, capsys):
    capsys.readouterr()
    main(argv)
    return capsys.readouterr().err
