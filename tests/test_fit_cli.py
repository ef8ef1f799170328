"""``jaxlrl fit`` end to end (in-process, small synthetic dataset)."""

import json

import pytest

from jaxlrl.cli import main

ARGS = [
    "fit",
    "--synthetic",
    "--variations",
    "2",
    "--frames",
    "20",
    "--model",
    "gpdm",
    "--iters",
    "30",
    "--json",
]


@pytest.mark.slow
def test_fit_cli_json_checkpoint_figure_and_no_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(ARGS + ["--out", str(out)]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for k in ("objective", "rmse", "max_jump_ratio", "trustworthiness", "continuity"):
        assert isinstance(res[k], float)
    assert (out / "latent_map.png").stat().st_size > 0 and (out / "fit.json").exists()
    saved = json.loads((out / "fit.json").read_text())
    assert saved["iterations"] == saved["n_iters"] <= 30
    assert saved["stop_reason"] in ("ftol", "gtol", "iteration_cap")
    assert saved["converged"] == (saved["stop_reason"] != "iteration_cap")
    from jaxlrl.latent import load_model

    m, meta = load_model(out / "model")
    assert meta["dataset"] is not None and m.x.shape[1] == 2
    # an existing folder is never silently overwritten
    assert main(ARGS + ["--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    # resume continues (here: an already finished fit) and reproduces the result
    assert main(ARGS + ["--out", str(out), "--resume"]) == 0
    res2 = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res2["objective"] == res["objective"]


def test_fit_cli_bad_input(tmp_path, capsys):
    assert (
        main(
            [
                "fit",
                "--asf",
                str(tmp_path / "missing.asf"),
                "--amc",
                "x.amc",
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    assert "file not found" in capsys.readouterr().err


@pytest.mark.slow
def test_fit_cli_sparse_reports_choice_time_and_metrics(tmp_path, capsys):
    out = tmp_path / "sparse"
    args = ARGS[:-3] + ["--iters", "10", "--sparse", "12", "--json", "--out", str(out)]
    assert main(args) == 0
    cap = capsys.readouterr()
    res = json.loads(cap.out.strip().splitlines()[-1])
    assert res["sparse"] == 12 and "12 inducing points" in res["approximation"]
    assert "fit: sparse GP" not in cap.err  # stderr stays for errors and signals
    plain = tmp_path / "plain"
    assert main([*ARGS[:-3], "--iters", "2", "--sparse", "12", "--out", str(plain)]) == 0
    assert "fit: sparse GP with 12 inducing points" in capsys.readouterr().out
    assert res["fit_seconds"] > 0 and isinstance(res["continuity"], float)
    from jaxlrl.latent import load_model

    m, _ = load_model(out / "model")
    assert m.spec.sparse == 12 and m.arrays.z_y.shape == (12, 2)
    # the grid, the planner and the exports work on the sparse model unchanged
    tasks = tmp_path / "tasks.json"
    box = {"min": [-2, 12, 18], "max": [2, 15, 23]}
    tasks.write_text(
        json.dumps(
            {"seeds": 2, "learner": {"episodes": 10}, "task": [{"name": "a", "target": box}]}
        )
    )
    plan = tmp_path / "plan"
    argv = ["plan", "--model", str(out), "--tasks", str(tasks), "--out", str(plan)]
    assert main([*argv, "--no-animate", "--json"]) == 0
    summary = json.loads((plan / "summary.json").read_text())
    assert [r["name"] for r in summary["tasks"]] == ["a"]
    assert (plan / "exports/punch_a.bvh").is_file()


def test_fit_cli_refuses_too_large_input_before_the_run_folder(tmp_path, capsys):
    """~200,000 frames with the exact GP: one line naming frames, memory and --sparse, exit
    2, and no run folder written."""
    out = tmp_path / "huge"
    argv = ["fit", "--synthetic", "--variations", "1700", "--sparse", "0", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "203956 frames: the exact GP needs about" in err and "--sparse 200" in err
    assert "Traceback" not in err and not out.exists()


def test_fit_cli_pca_dyn_model(tmp_path, capsys):
    """A kind added to the model table is a ``--model`` choice and fits end to end."""
    from jaxlrl.latent import dynamics_predict, load_model

    out = tmp_path / "pd"
    args = [a if a != "gpdm" else "pca_dyn" for a in ARGS]
    assert main(args[:-2] + ["5", "--json", "--out", str(out)]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert isinstance(res["objective"], float)
    m, meta = load_model(out / "model")
    assert m.spec.model == meta["config"]["model"] == "pca_dyn"
    assert dynamics_predict(m, m.x[:3])[0].shape == (3, 2)


def test_fit_cli_w_update_profile_exact_sparse_and_refused(tmp_path, capsys):
    """``--w-update profile`` fits the closed-form channel scales end to end, exact and
    sparse (the checkpoint says so); on a model without W it is refused in one line naming
    ``w_update``, exit 2, before any run folder is written."""
    from jaxlrl.latent import load_model

    for extra in ([], ["--sparse", "12"]):
        out = tmp_path / f"profile{len(extra)}"
        argv = [*ARGS[:-2], "5", "--w-update", "profile", *extra, "--json", "--out", str(out)]
        assert main(argv) == 0
        res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert isinstance(res["objective"], float)
        m, meta = load_model(out / "model")
        assert m.spec.w_update == meta["config"]["w_update"] == "profile"
        assert m.spec.sparse == (12 if extra else 0)
    bad = tmp_path / "bad"
    assert main([*ARGS, "--w-update", "profile", "--model", "gplvm", "--out", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "has none" in err and "w_update" in err and "Traceback" not in err
    assert not bad.exists()
