"""`smatui report --rule curve|paper` on a per-cycle CSV with one strong bundle at 118 degC."""

import json

import numpy as np

from smatui.analysis import maxlife_curve as mc
from smatui.cli import main

C1 = (100, 118, 130, 140, 160, 175, 200, 230)
C2 = (100, 120, 140, 160, 190, 220)


def write_campaign(path, strong=None):
    rng = np.random.default_rng(0)
    strong = strong or {}
    rows = ["controller,t_set_c,cycle,f_max_n,bundle"]
    for gen, temps in (("C1", C1), ("C2", C2)):
        for t in temps:
            c = strong.get((gen, t), float(mc.curve(t, 1.6, 128.0, 9.0, 188.0, 0.015) + rng.normal(0, 0.03)))
            for v in range(1, 101):
                f = (2.2 - c) * (0.6 * np.exp(-0.3 * v) + 0.4 * np.exp(-0.06 * v)) + c + rng.normal(0, 0.01)
                rows.append(f"{gen},{t},{v},{f:.5f},B-{gen}-{t}")
    path.write_text("\n".join(rows) + "\n")


def report(capsys, *args):
    assert main(["report", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_curve_is_the_default_and_paper_is_kept_for_comparison(tmp_path, capsys):
    csv = tmp_path / "campaign.csv"
    write_campaign(csv, {("C1", 118): 1.75})
    curve = report(capsys, "--csv", str(csv))
    paper = report(capsys, "--csv", str(csv), "--rule", "paper")
    assert curve["rule"] == "curve" and 145 < curve["max_life_temperature_c"]["recommended"] < 170
    assert len(curve["recommended_ci_c"]) == 2 and curve["suspect_trials"] == ["campaign:C1-118C-B-C1-118"]
    assert paper["rule"] == "paper" and paper["max_life_temperature_c"]["recommended"] == 118
    assert set(paper) >= {"recommended_ci_c", "suspect_trials"}  # same shape whichever rule


def test_unknown_rule_is_refused(tmp_path, capsys):
    csv = tmp_path / "campaign.csv"
    write_campaign(csv)
    assert main(["report", "--csv", str(csv), "--rule", "lowest"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'lowest'" in err and len(err.strip().splitlines()) == 1
