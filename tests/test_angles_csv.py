"""Joint-angle CSV takes: a CMU take converted to CSV reads back bit-identical to its AMC,
through the parser, the one data source (``load_dataset``), a run config and ``jaxlrl
inspect``; malformed files name ``file:line:column``."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest

from jaxlrl.cli import main
from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import DataSource, load_amc, load_asf, load_dataset, load_takes
from jaxlrl.motion.angles_csv import load_angles_csv, parse_angles_csv, save_angles_csv
from jaxlrl.pipeline import PlanConfig


def amc_to_csv(amc_text: str, sk) -> str:
    """The AMC's value tokens copied verbatim into CSV cells (no float parsing here), with
    a header of ``bone.dof`` names: independent of both readers."""
    dofs = {"root": sk.root_order, **{b.name: b.dofs for b in sk.bones if b.dofs}}
    header = [f"{b}.{d}" for b in dofs for d in dofs[b]]
    rows, cur = [], None
    for raw in amc_text.splitlines():
        t = raw.split()
        if not t or t[0][0] in "#:":
            continue
        if len(t) == 1 and t[0].isdigit():
            cur = {}
            rows.append(cur)
        else:
            cur.update({f"{t[0]}.{d}": v for d, v in zip(dofs[t[0]], t[1:])})
    return "\n".join([",".join(header)] + [",".join(r[h] for h in header) for r in rows]) + "\n"


@pytest.fixture(scope="module")
def cmu(cmu_path, tmp_path_factory):
    sk = load_asf(cmu_path / "13.asf")
    folder = tmp_path_factory.mktemp("csv")
    csv = folder / "13_17.csv"
    csv.write_text(amc_to_csv((cmu_path / "13_17.amc").read_text(), sk))
    return sk, cmu_path / "13.asf", cmu_path / "13_17.amc", csv


def test_csv_of_a_cmu_take_equals_its_amc_bit_for_bit(cmu):
    sk, _, amc, csv = cmu
    ref = load_amc(amc, sk)
    got = load_angles_csv(csv, sk)
    assert got.shape == ref.shape == (4840, 62) and got.dtype == np.float64
    assert got.tobytes() == ref.tobytes()
    # a changed cell shows (positive control of the comparison)
    lines = csv.read_text().splitlines()
    cells = lines[7].split(",")
    cells[10] = repr(float(cells[10]) + 1e-9)
    lines[7] = ",".join(cells)
    assert parse_angles_csv("\n".join(lines), sk).tobytes() != ref.tobytes()


def test_columns_in_any_order(cmu):
    sk, _, amc, csv = cmu
    lines = csv.read_text().splitlines()[:40]
    table = [line.split(",") for line in lines]
    perm = list(range(len(table[0])))
    random.Random(0).shuffle(perm)
    shuffled = "\n".join(",".join(row[k] for k in perm) for row in table)
    np.testing.assert_array_equal(parse_angles_csv(shuffled, sk), load_amc(amc, sk)[:39])


def test_save_reads_back_exactly(cmu, tmp_path):
    sk, _, amc, _ = cmu
    poses = load_amc(amc, sk)[:50] * (1 + 1e-13)
    save_angles_csv(tmp_path / "a.csv", sk, poses)
    assert load_angles_csv(tmp_path / "a.csv", sk).tobytes() == poses.tobytes()


def test_load_dataset_of_the_csv_equals_that_of_the_amc(cmu):
    _, asf, amc, csv = cmu
    ds_amc = load_dataset(DataSource(kind="asf_amc", asf=str(asf), amc=(str(amc),)))
    ds_csv = load_dataset(DataSource(kind="asf_amc", asf=str(asf), amc=(str(csv),)))
    assert ds_csv.Y.tobytes() == ds_amc.Y.tobytes() and ds_csv.Y.shape[0] > 100
    assert ds_csv.seq_starts.tolist() == ds_amc.seq_starts.tolist()
    assert ds_csv.labels == ds_amc.labels
    # a run config names it as a table, as config.json stores it
    cfg = PlanConfig(data={"kind": "asf_amc", "asf": str(asf), "amc": [str(csv)]})
    sk, takes, _ = load_takes(cfg.source)
    assert [name for name, _, _ in takes] == ["13_17"] and takes[0][2] == 120.0


def test_inspect_reads_a_csv_take(cmu, capsys):
    _, asf, _, csv = cmu
    assert main(["inspect", "--asf", str(asf), "--amc", str(csv), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == {"13_17": 4840} and len(out["punches"]) >= 8


@pytest.mark.parametrize(
    ("edit", "where", "words"),
    [
        (lambda h, r: [h.replace("lfemur.rx", "lfemur.tx"), *r], ":1:", "unknown channel"),
        (lambda h, r: [h.replace("lfemur.ry", "lfemur.rx"), *r], ":1:", "given twice"),
        (lambda h, r: [h.rsplit(",", 1)[0], *(x.rsplit(",", 1)[0] for x in r)], ":1 ", "missing"),
        (lambda h, r: r, ":1:1 ", "header row"),
        (lambda h, r: [h, r[0], r[1] + ",0"], ":3 [row]", "expected 62 cells"),
        (lambda h, r: [h, r[0].replace(",", ",x,", 1).rsplit(",", 1)[0]], ":2:2 ", "a number"),
        (lambda h, r: [h, r[0], ",".join(["1e300", *r[1].split(",")[1:]])], ":3:1 ", "finite"),
        (lambda h, r: [h], ":1", "no frame rows"),
        (lambda h, r: [], ":1", "empty file"),
    ],
)
def test_malformed_csv_names_file_line_column(cmu, tmp_path, edit, where, words):
    sk, _, _, csv = cmu
    head, *rows = csv.read_text().splitlines()[:3]
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(edit(head, rows)) + "\n")
    with pytest.raises(JaxlrlError) as err:
        load_angles_csv(bad, sk)
    assert f"{bad}{where}" in str(err.value) and words in str(err.value)


def test_non_numeric_cell_names_its_channel(cmu, tmp_path):
    sk, _, _, csv = cmu
    head, row = csv.read_text().splitlines()[:2]
    cells = row.split(",")
    k = head.split(",").index("lhumerus.rz")
    cells[k] = "12..5"
    bad = tmp_path / "t.csv"
    bad.write_text(f"{head}\n\n{','.join(cells)}\n")
    with pytest.raises(JaxlrlError) as err:
        load_angles_csv(bad, sk)
    assert str(err.value) == (f"{bad}:3:{k + 1} [lhumerus.rz]: expected a number, got '12..5'")
    assert (err.value.line, err.value.column, err.value.field) == (3, k + 1, "lhumerus.rz")
