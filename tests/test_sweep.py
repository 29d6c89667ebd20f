"""Design sweeps without Dask: the tensegrity-sweep/1 format (bad files refused in one line naming the field),
the cases (grid order, a Latin hypercube's strata, keys), a case's scenario for the studio, failing and
diverging cases recorded as rows, results parts and resume by key (structures.sweep)."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest

from helpers import assert_user_error, run
from structures import formats
from structures.model import StructureError
from structures.simulate import simulate
from structures.sweep import case_scenario, cases, load_sweep, run_serial, sweep_from_dict
from structures.sweep import results as sweep_results
from structures.sweep import runner

ASSETS = Path(__file__).resolve().parent.parent / "assets"
TBAR = str(ASSETS / "tbar_control.json")
#: metric columns that must agree bit for bit between runs of the same case (wall time aside)
EXACT = ("status", "message", "reached", "final_error_m", "peak_error_m", "peak_force_density_n_per_m",
         "peak_tension_n", "infeasible_steps", "min_clearance_m", "mass_kg")


def tbar_sweep(**changes) -> dict:
    """A tiny sweep of the T-bar's position control (0.5 s, 50 steps a case)."""
    base = json.loads(Path(TBAR).read_text())
    base["duration"] = 0.5
    d = {"format": "tensegrity-sweep/1", "name": "tiny", "scenario": base,
         "parameters": [{"name": "psi", "path": "control.objectives[0].psi", "values": [2, 3]},
                        {"name": "theta", "path": "control.objectives[0].theta", "range": [1.0, 2.0], "num": 3}]}
    d.update(changes)
    return d


def exact(rows: list[dict]) -> list[tuple]:
    return [tuple(r[c] for c in ("key", *EXACT)) for r in rows]


# ====================================================================== the file format

def _with(path: str, value):
    d = tbar_sweep()
    target, *keys = path.split("/")
    obj = d
    for k in [target, *keys][:-1]:
        obj = obj[int(k)] if isinstance(obj, list) else obj[k]
    last = [target, *keys][-1]
    if isinstance(obj, list):
        obj[int(last)] = value
    else:
        obj[last] = value
    return d


BAD = [
    (_with("format", "tensegrity-scenario/1"), "format: expected tensegrity-sweep/1"),
    (_with("colour", 1), "unknown field 'colour'"),
    (_with("parameters", []), "parameters: expected 1 to 32 parameters"),
    (_with("parameters/0/path", "control..psi"), "parameters[0].path: cannot read the path"),
    (_with("parameters/0/path", "control.objectives[3].psi"), "parameters[0].path: control.objectives[3].psi: [3] "
                                                               "does not exist"),
    (_with("parameters/0/path", "control.gains.psi"), "parameters[0].path: control.gains.psi: 'gains' is not in"),
    (_with("parameters/0/path", "control.objectivs[0].psi"), "'objectivs' is not in the base; did you mean "
                                                              "'objectives'?"),
    (_with("parameters/0/path", "control.objectives[0].pis"), "'pis' is not in the base; did you mean 'psi'?"),
    (_with("parameters/0/path", "structure.params.stifness"), "parameters[0].path: preset 'tbar' has no parameter "
                                                               "'stifness'"),
    (_with("parameters/0/path", "recipe.steps[0].params.alpha_T"), "parameters[0].path: a recipe path, but the "
                                                                     "sweep has no recipe"),
    (_with("parameters/0/path", "control.objectives[0][*]"), "parameters[0].path: control.objectives[0][*]: [*] "
                                                              "needs a non-empty list there"),
    (_with("parameters/1/range", [2.0, 1.0]), "parameters[1].range: low must be below high"),
    (_with("parameters/1/num", 0), "parameters[1].num: expected a whole number from 1"),
    (_with("parameters/0/values", []), "parameters[0].values: expected at least one value"),
    (_with("parameters/0/range", [1, 2]), "parameters[0]: give either values (a list) or range"),
    (_with("parameters/1/name", "status"), "parameters[1].name: 'status' is a results column"),
    (_with("parameters/1/name", "psi"), "parameters[1].name: 'psi' names two parameters"),
    (_with("sampling", {"method": "sobol"}), "sampling.method: unknown method 'sobol'"),
    (_with("sampling", {"method": "lhs", "samples": 4}), "parameters[0].values: a Latin hypercube samples ranges"),
    (_with("metrics", ["reached", "speed"]), "metrics[1]: unknown metric 'speed'"),
    (_with("pareto", ["mass_kg", "wall_s"]), None),  # both recorded (all metrics by default): fine
    (_with("metrics", ["reached"]), "pareto: 'final_error_m' is not among the metrics recorded"),
    (_with("reach_tolerance", -1), "reach_tolerance: must be positive"),
    (_with("scenario", {"format": "tensegrity-scenario/1", "duration": 1}), "scenario: missing field 'structure'"),
    (tbar_sweep(parameters=[{"name": f"p{i}", "path": "control.objectives[0].psi", "values": list(range(1, 40))}
                            for i in range(5)]),
     "parameters: the grid holds 90,224,199 cases; the limit is 100,000"),
]


@pytest.mark.parametrize("d, fragment", BAD)
def test_bad_sweep_refused_in_one_line_naming_the_field(d, fragment):
    if fragment is None:
        sweep_from_dict(d)
        return
    with pytest.raises(StructureError) as exc:
        sweep_from_dict(d, source="s.json")
    msg = str(exc.value)
    assert msg.startswith("s.json: ") and "\n" not in msg
    assert fragment in msg, msg


def test_cli_refuses_a_bad_sweep_file_with_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_with("parameters/0/path", "control.objectives[0].psy")))
    code, _, err = run(capsys, "sweep", path, "--out", tmp_path / "out", "--serial")
    assert_user_error(code, err, "bad.json: parameters[0].path: control.objectives[0].psy", "'psy' is not in")
    assert not (tmp_path / "out").exists()


def test_cli_refuses_not_json_and_scheduler_with_workers(tmp_path, capsys):
    path = tmp_path / "s.json"
    path.write_text("{not json")
    code, _, err = run(capsys, "sweep", path, "--out", tmp_path / "o")
    assert_user_error(code, err, "s.json")
    path.write_text(json.dumps(tbar_sweep()))
    code, _, err = run(capsys, "sweep", path, "--out", tmp_path / "o", "--scheduler", "tcp://x:1", "--workers", "2")
    assert_user_error(code, err, "--scheduler", "--workers")


def test_scenario_file_relative_to_the_sweep_and_its_structure_read_in(tmp_path):
    s = formats.build_preset("tbar")
    formats.save_structure(s, tmp_path / "bar.json")
    sc = json.loads(Path(TBAR).read_text()) | {"structure": "bar.json", "duration": 0.2}
    (tmp_path / "sc.json").write_text(json.dumps(sc))
    (tmp_path / "sw.json").write_text(json.dumps(tbar_sweep(scenario="sc.json", parameters=[
        {"name": "k3", "path": "structure.strings[3].stiffness", "values": [50.0, 60.0]},
        {"name": "all_k", "path": "structure.strings[*].damping", "values": [0.5]}])))
    sw = load_sweep(tmp_path / "sw.json")
    assert isinstance(sw.base["structure"], dict)  # inline: a case needs no file
    d = case_scenario(sw, {"k3": 60.0, "all_k": 0.5})
    assert [e["damping"] for e in d["structure"]["strings"]] == [0.5] * 4
    assert d["structure"]["strings"][3]["stiffness"] == 60.0
    assert d["structure"]["strings"][2]["stiffness"] == s.stiffness[2]


# ====================================================================== cases

def test_grid_cases_in_order_last_parameter_fastest():
    sw = sweep_from_dict(tbar_sweep())
    assert [tuple(c.values.values()) for c in cases(sw)] == [
        (2, 1.0), (2, 1.5), (2, 2.0), (3, 1.0), (3, 1.5), (3, 2.0)]


def test_latin_hypercube_one_point_per_stratum_and_seeded():
    params = [{"name": "psi", "path": "control.objectives[0].psi", "range": [1.0, 5.0]},
              {"name": "theta", "path": "control.objectives[0].theta", "range": [0.5, 1.5]}]
    d = tbar_sweep(parameters=params, sampling={"method": "lhs", "samples": 8, "seed": 7})
    values = [c.values for c in cases(sweep_from_dict(d))]
    for name, (lo, hi) in (("psi", (1.0, 5.0)), ("theta", (0.5, 1.5))):
        strata = sorted(int((v[name] - lo) / (hi - lo) * 8) for v in values)
        assert strata == list(range(8))  # a Latin hypercube: each eighth of the range holds one point
    again = [c.values for c in cases(sweep_from_dict(d))]
    other = [c.values for c in cases(sweep_from_dict(d | {"sampling": {"method": "lhs", "samples": 8, "seed": 8}}))]
    assert again == values and other != values


def test_keys_name_the_case_not_the_sweep():
    a = cases(sweep_from_dict(tbar_sweep()))
    b = cases(sweep_from_dict(tbar_sweep(name="another name", description="x")))
    assert [c.key for c in a] == [c.key for c in b]
    assert len({c.key for c in a}) == len(a)
    longer = tbar_sweep()
    longer["scenario"]["duration"] = 0.6
    assert not {c.key for c in cases(sweep_from_dict(longer))} & {c.key for c in a}


# ====================================================================== running and recording

def test_failing_and_diverging_cases_are_rows_not_a_crashed_sweep(tmp_path):
    d = tbar_sweep(parameters=[
        {"name": "rest_ratio", "path": "structure.params.rest_ratio", "values": [0.5, 1.5]},
        {"name": "psi", "path": "control.objectives[0].psi", "values": [3, 1e9]}])
    rows = run_serial(sweep_from_dict(d), tmp_path / "out").rows
    by = {(r["rest_ratio"], r["psi"]): r for r in rows}
    assert by[0.5, 3.0]["status"] == "ok" and by[0.5, 3.0]["message"] == ""
    bad = by[1.5, 3.0]
    assert bad["status"] == "failed" and "rest_ratio" in bad["message"] and "\n" not in bad["message"]
    assert bad["peak_tension_n"] is None and bad["wall_s"] > 0
    assert by[0.5, 1e9]["status"] == "diverged" and by[0.5, 1e9]["message"].startswith("diverged")
    assert by[0.5, 1e9]["reached"] is False
    assert [r["case"] for r in sweep_results.read_table(tmp_path / "out")] == [0, 1, 2, 3]


def test_a_case_that_raises_is_a_failed_row(monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr("structures.simulate.simulate", boom)
    rows = run_serial(sweep_from_dict(tbar_sweep())).rows
    assert {r["status"] for r in rows} == {"failed"}
    assert all(r["message"].startswith("RuntimeError: solver exploded") for r in rows)


def test_metrics_are_the_runs_own_figures():
    sw = sweep_from_dict(tbar_sweep(parameters=[
        {"name": "psi", "path": "control.objectives[0].psi", "values": [3]}]))
    row = run_serial(sw).rows[0]
    sc = formats.scenario_from_dict(case_scenario(sw, row))
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    assert row["peak_tension_n"] == float(traj.tension.max())
    assert row["peak_force_density_n_per_m"] == float(traj.gamma.max())
    assert row["min_clearance_m"] == float(traj.extra["clearance_min"].min())
    target = np.array([0.5, 0.5])  # the file's target for n1 and n2 (x, y)
    final = np.abs(traj.N[-1][:2, :2] - target[:, None]).max()
    peak = np.abs(traj.N[:, :2, :2] - target[None, :, None]).max()
    assert row["final_error_m"] == pytest.approx(final, rel=1e-12)
    assert row["peak_error_m"] == pytest.approx(peak, rel=1e-12)
    assert row["reached"] is bool(final <= sw.reach_tolerance)
    assert row["mass_kg"] == 2.0  # two 1 kg bars


def test_case_scenario_reproduces_the_row_bit_for_bit():
    """What the studio loads for a point of the plot is the case that ran."""
    sw = sweep_from_dict(tbar_sweep())
    rows = run_serial(sw).rows
    row = rows[4]
    d = case_scenario(sw, row)
    assert d["control"]["objectives"][0]["psi"] == row["psi"]
    assert d["control"]["objectives"][0]["theta"] == row["theta"]
    again = runner.run_case(sw, cases(sw)[4])
    assert exact([again]) == exact([row])
    with pytest.raises(StructureError, match="no value for theta"):
        case_scenario(sw, {"psi": 2})


def test_recipe_parameter_rebuilds_the_structure():
    from structures import compose

    recipe = compose.tkd1_recipe(1, dim=2).to_dict()
    base = {"format": "tensegrity-scenario/1", "structure": {"preset": "tbar"}, "duration": 0.05, "dt": 0.01}
    d = {"format": "tensegrity-sweep/1", "scenario": base, "recipe": recipe,
         "parameters": [{"name": "alpha", "path": "recipe.steps[0].params.alpha_T", "values": [30.0, 60.0]}],
         "metrics": ["mass_kg", "min_clearance_m"], "pareto": ["mass_kg", "min_clearance_m"]}
    sw = sweep_from_dict(d)
    rows = run_serial(sw).rows
    assert [r["status"] for r in rows] == ["ok", "ok"]
    tall = formats.structure_from_dict(case_scenario(sw, rows[1])["structure"])
    flat = formats.structure_from_dict(case_scenario(sw, rows[0])["structure"])
    assert tall.N[1].max() > flat.N[1].max()  # the T-bar's radial bar grows with its angle
    with pytest.raises(StructureError, match=r"recipe.stepz\[0\]|'stepz' is not in"):
        sweep_from_dict(d | {"parameters": [{"name": "a", "path": "recipe.stepz[0].params.alpha_T", "values": [1]}]})


def test_resume_skips_recorded_keys_and_reads_a_key_once(tmp_path):
    sw = sweep_from_dict(tbar_sweep())
    full = run_serial(sw).rows
    out = tmp_path / "out"
    first = run_serial(sweep_from_dict(tbar_sweep(parameters=[tbar_sweep()["parameters"][0] | {"values": [2]},
                                                              tbar_sweep()["parameters"][1]])), out)
    assert first.ran == 3
    again = run_serial(sw, out)
    assert (again.skipped, again.ran) == (3, 3)
    assert exact(again.rows) == exact(full)
    parts = sweep_results.read_rows(out)
    assert sorted(parts) == sorted(r["key"] for r in full)
    # a key written twice (a crash between a compaction and its clean-up) is read once
    sweep_results.write_part(out, [again.rows[0]], sweep_results.schema(sw))
    assert len(sweep_results.read_rows(out)) == 6
    assert run_serial(sw, out).ran == 0
    renamed = tbar_sweep()
    renamed["parameters"][0]["name"] = "gain"  # the same cases, a column named otherwise
    table = run_serial(sweep_from_dict(renamed), out)
    assert table.ran == 0 and [r["gain"] for r in table.rows] == [r["psi"] for r in full]


def test_out_that_is_a_file_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(StructureError, match="exists and is not a folder"):
        run_serial(sweep_from_dict(tbar_sweep()), f)


def test_cli_refuses_an_out_file_and_another_sweeps_folder_before_its_bar(tmp_path, capsys):
    """--out a file, or a folder holding another sweep's results (none of its cases this sweep's): one error
    line, no progress bar drawn, the folder as it was; a folder sharing cases (the sweep extended) resumes."""
    path = tmp_path / "s.json"
    path.write_text(json.dumps(tbar_sweep()))
    f = tmp_path / "file"
    f.write_text("x")
    code, _, err = run(capsys, "sweep", path, "--out", f, "--serial")
    assert code == 2 and err.strip() == f"tensegrity: error: --out {f}: exists and is not a folder"
    other = tmp_path / "other.json"
    other.write_text(json.dumps(tbar_sweep(name="other", parameters=[
        {"name": "psi", "path": "control.objectives[0].psi", "values": [7, 8]}])))
    assert run(capsys, "sweep", other, "--out", tmp_path / "o", "--serial", "--quiet")[0] == 0
    before = {q.name: q.read_bytes() for q in (tmp_path / "o").rglob("*") if q.is_file()}
    code, _, err = run(capsys, "sweep", path, "--out", tmp_path / "o", "--serial")
    assert code == 2 and "%|" not in err, err
    assert err.strip() == (f"tensegrity: error: --out {tmp_path / 'o'}: holds the results of another sweep ('other'):"
                           f" 2 cases, none of them this one's; choose another folder or move that one")
    assert {q.name: q.read_bytes() for q in (tmp_path / "o").rglob("*") if q.is_file()} == before
    more = tmp_path / "more.json"  # the other sweep with a third value: its two cases are reused
    more.write_text(json.dumps(tbar_sweep(name="other", parameters=[
        {"name": "psi", "path": "control.objectives[0].psi", "values": [7, 8, 9]}])))
    code, out, _ = run(capsys, "sweep", more, "--out", tmp_path / "o", "--serial", "--quiet")
    assert code == 0 and "1 run now, 2 recorded before" in out


def test_plots_written_and_page_self_contained(tmp_path):
    from structures.sweep import plots

    sw = sweep_from_dict(tbar_sweep(description="</script><b>x</b>"))
    rows = run_serial(sw).rows
    paths = plots.write_plots(sw, rows, tmp_path)
    assert sorted(p.name for p in paths) == ["sweep.html", "sweep_pareto.png", "sweep_psi.png", "sweep_theta.png"]
    for p in paths[:-1]:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (tmp_path / "sweep.html").read_text()
    assert "http://" not in page.replace("http://www.w3.org/2000/svg", "") and "https://" not in page
    assert page.count("</script>") == 1  # the user's text cannot close the script
    assert "<b>x</b>" not in page.split("<script>")[0]  # shown as text by the script, not as markup


def test_constant_metrics_are_named_in_the_title_not_drawn_as_panels():
    from structures.sweep.plots import varying_metrics

    rows = [{"reached": True, "mass_kg": 20.5, "peak_error_m": 0.1, "min_clearance_m": None},
            {"reached": True, "mass_kg": 20.5, "peak_error_m": 0.3, "min_clearance_m": None},
            {"reached": True, "mass_kg": None, "peak_error_m": 0.2, "min_clearance_m": None}]
    metrics = ["reached", "peak_error_m", "mass_kg", "min_clearance_m"]
    assert varying_metrics(rows, metrics) == (["peak_error_m", "min_clearance_m"], {"reached": 1.0, "mass_kg": 20.5})
    flat = [{"reached": True, "mass_kg": 20.5}] * 2  # nothing varies: every panel kept
    assert varying_metrics(flat, ["reached", "mass_kg"]) == (["reached", "mass_kg"], {})


def test_pareto_front_by_hand():
    from structures.sweep.plots import pareto_front

    rows = [{"status": "ok", "a": 1.0, "b": 5.0}, {"status": "ok", "a": 2.0, "b": 3.0},
            {"status": "ok", "a": 3.0, "b": 4.0}, {"status": "ok", "a": 4.0, "b": 1.0},
            {"status": "diverged", "a": 0.0, "b": 0.0}, {"status": "ok", "a": None, "b": 0.0}]
    assert pareto_front(rows, "a", "b") == [0, 1, 3]  # row 2 is beaten by row 1; 4 diverged; 5 has no a
    rows2 = copy.deepcopy(rows)
    for r in rows2:
        r["min_clearance_m"] = r.pop("b")  # higher is better
    assert pareto_front(rows2, "a", "min_clearance_m") == [0]


def test_cli_serial_sweep_writes_table_and_plots(tmp_path, capsys):
    path = tmp_path / "s.json"
    path.write_text(json.dumps(tbar_sweep()))
    code, out, err = run(capsys, "sweep", path, "--out", tmp_path / "o", "--serial", "--quiet")
    assert code == 0, err
    assert out.startswith("tiny: 6 cases (6 ok); 6 run now, 0 recorded before;")
    first = out.splitlines()[0]  # the cases' time and the whole command's (a cluster's start is no case's)
    assert re.fullmatch(r".*; \d+\.\d s running cases, \d+\.\d s in all", first), first
    names = {p.name for p in (tmp_path / "o").iterdir()}
    assert {"results.parquet", "results.csv", "sweep.json", "sweep.html", "sweep_pareto.png", "sweep_psi.png",
            "sweep_theta.png", "parts"} == names
    assert (tmp_path / "o" / "results.csv").read_text().splitlines()[0].startswith('"case","key","psi","theta",'
                                                                                  '"status","message","reached"')
    code, out, _ = run(capsys, "sweep", path, "--out", tmp_path / "o", "--serial", "--quiet")
    assert code == 0 and "0 run now, 6 recorded before" in out


def test_cli_interrupted_sweep_says_what_it_kept_and_resumes_saying_so(tmp_path, capsys, monkeypatch):
    path = tmp_path / "s.json"
    path.write_text(json.dumps(tbar_sweep()))
    calls, real = [], runner.run_case

    def ctrl_c_at_the_third(sweep, case):
        calls.append(case.index)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(sweep, case)

    monkeypatch.setattr(runner, "run_case", ctrl_c_at_the_third)
    code, _, err = run(capsys, "sweep", path, "--out", tmp_path / "o", "--serial", "--quiet")
    assert code == 130 and "Traceback" not in err
    assert err.strip().splitlines()[-1] == (f"tensegrity: interrupted: 2 of 6 cases recorded in {tmp_path / 'o'}; "
                                            f"run the same command again to resume")
    monkeypatch.setattr(runner, "run_case", real)
    code, out, err = run(capsys, "sweep", path, "--out", tmp_path / "o", "--serial", "--quiet")
    assert code == 0 and "4 run now, 2 recorded before" in out
    assert f"tensegrity: resuming: 2 of 6 cases already recorded in {tmp_path / 'o'}" in err


def test_sweep_page_draws_every_case_and_redraws_on_new_axes(browser, tmp_path):
    from structures.sweep import plots

    sw = sweep_from_dict(tbar_sweep())
    rows = run_serial(sw).rows
    page_path = tmp_path / "sweep.html"
    page_path.write_text(plots.html_page(sw, rows))
    page = browser.new_page()
    try:
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(page_path.as_uri())
        assert page.locator("#plot circle").count() == 6
        assert page.locator("#table tr").count() == 7  # header + one row per case
        page.select_option("#x", "psi")
        page.select_option("#y", "peak_tension_n")
        cx = sorted({round(float(c), 3) for c in page.eval_on_selector_all("#plot circle",
                                                                           "cs => cs.map(c => c.getAttribute('cx'))")})
        assert len(cx) == 2  # two values of psi
        assert page.locator("#plot polyline").count() == 1  # the front of the chosen pair
        page.select_option("#x", "peak_error_m")
        page.select_option("#y", "min_clearance_m")  # higher is better
        shown = page.eval_on_selector("#plot polyline", "p => p.getAttribute('points').trim().split(' ').length")
        assert shown == len(plots.pareto_front(rows, "peak_error_m", "min_clearance_m"))  # the page's own front
        assert not errors, errors
    finally:
        page.close()


def test_sweep_page_marks_a_front_of_one_point_and_drops_a_stale_tip(browser, tmp_path):
    from structures.sweep import plots

    sw = sweep_from_dict(tbar_sweep())
    rows = [{"case": i, "key": str(i), "psi": 2.0 + i, "theta": 1.0, "status": "ok", "message": "",
             "peak_error_m": e, "peak_tension_n": t} for i, (e, t) in enumerate([(0.1, 10.0), (0.2, 20.0),
                                                                                 (0.3, 15.0)])]
    page_path = tmp_path / "sweep.html"  # case 0 beats both others on both figures: a front of one point
    page_path.write_text(plots.html_page(sw, rows))
    page = browser.new_page()
    try:
        page.goto(page_path.as_uri())
        page.select_option("#x", "peak_error_m")
        page.select_option("#y", "peak_tension_n")
        red = page.eval_on_selector_all("#plot circle", "cs => cs.filter(c => c.getAttribute('fill') === "
                                                        "'#d62728').map(c => +c.dataset.case)")
        assert red == [1]  # case 0 of the rows, "case 1" for people: drawn red, though a polyline of one point
        assert "numbered from 1" in page.locator("#desc").text_content()  # shows nothing
        box = page.locator('#plot circle[data-case="3"]').bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        page.mouse.move(x, y)
        assert page.locator("#tip").is_visible()
        page.select_option("#x", "psi")  # the hovered circle is redrawn elsewhere: its tip goes
        if page.locator("#tip").is_visible():  # then only a circle drawn under the pointer may show its own
            under = page.evaluate("([x, y]) => { const e = document.elementFromPoint(x, y); "
                                  "return e && e.dataset && e.dataset.case !== undefined ? e.dataset.case : null; }",
                                  [x, y])
            assert under is not None and f"case: {under}" in page.locator("#tip").text_content()
    finally:
        page.close()


@pytest.mark.parametrize("changes", [{}, {"parameters": [
    {"name": "psi", "path": "control.objectives[0].psi", "range": [1.0, 5.0]},
    {"name": "k", "path": "structure.params.stiffness", "range": [50.0, 150.0], "integer": True}],
    "sampling": {"method": "lhs", "samples": 5, "seed": 3}}])
def test_the_written_sweep_json_reads_back_to_the_same_cases(tmp_path, changes):
    """sweep.json in the results folder is what the studio opens a folder by: the same cases, the same keys."""
    sw = sweep_from_dict(tbar_sweep(**changes), base_dir=ASSETS)
    runner._prepare(sw, tmp_path)
    again = load_sweep(tmp_path / "sweep.json")
    assert [(c.values, c.key) for c in cases(again)] == [(c.values, c.key) for c in cases(sw)]


def test_csv_cells_that_start_like_a_formula_are_text_in_the_spreadsheet(tmp_path):
    import pyarrow as pa

    sch = pa.schema([("message", pa.string()), ("peak", pa.float64())])
    rows = [{"message": "=HYPERLINK(\"http://x\")", "peak": -1.5}, {"message": "@SUM(A1)", "peak": 2.0},
            {"message": "ok", "peak": None}]
    parquet, csv = sweep_results.write_table(tmp_path, rows, sch)
    lines = csv.read_text().splitlines()
    assert lines[1].startswith("\"'=HYPERLINK") and lines[2].startswith("\"'@SUM") and lines[3].startswith("\"ok\"")
    assert ",-1.5" in lines[1]  # a negative number stays a number
    assert [r["message"] for r in sweep_results.read_table(parquet)] == [r["message"] for r in rows]  # as given


def test_cli_exit_1_naming_the_first_failed_case_and_serial_with_workers_refused(tmp_path, capsys):
    d = tbar_sweep(parameters=[{"name": "rest_ratio", "path": "structure.params.rest_ratio", "values": [0.5, 1.5]}])
    path = tmp_path / "s.json"
    path.write_text(json.dumps(d))
    code, _, err = run(capsys, "sweep", path, "--out", tmp_path / "o", "--serial", "--workers", "2")
    assert_user_error(code, err, "--serial", "--workers")
    code, out, err = run(capsys, "sweep", path, "--out", tmp_path / "o", "--serial", "--quiet")
    assert code == 1 and "1 case failed" in err and "rest_ratio" in err, err
    assert "1 ok" in out and "1 failed" in out  # the sweep itself finished: its table and plots are written
    assert (tmp_path / "o" / "results.csv").exists()
