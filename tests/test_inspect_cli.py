"""``jaxlrl inspect``."""

import json

from jaxlrl.cli import main


def test_inspect_synthetic_json(capsys, tmp_path):
    assert main(["inspect", "--synthetic", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["channels"]) == 62 and out["frames"]["synthetic"] > 1000
    assert len(out["punches"]) == 30 and {"hand", "height", "start", "end"} <= set(
        out["punches"][0]
    )
    assert (tmp_path / "synthetic_strips.png").stat().st_size > 1000


def test_inspect_default_text(capsys):
    assert main(["inspect"]) == 0
    text = capsys.readouterr().out
    assert "62 channels" in text and "left  high 10" in text


def test_inspect_cmu(capsys, cmu_path, tmp_path):
    code = main(
        [
            "inspect",
            "--asf",
            str(cmu_path / "13.asf"),
            "--amc",
            str(cmu_path / "13_18.amc"),
            "--json",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == {"13_18": 3000} and len(out["punches"]) >= 8
    assert (tmp_path / "13_18_segmentation.png").exists() and (
        tmp_path / "13_18_strip.png"
    ).exists()


def test_inspect_bad_file(capsys, cmu_path, tmp_path):
    bad = tmp_path / "bad.amc"
    bad.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 1 2 3 4 5\n")
    code = main(["inspect", "--asf", str(cmu_path / "13.asf"), "--amc", str(bad)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "bad.amc:4" in err and "expected 6 values" in err
