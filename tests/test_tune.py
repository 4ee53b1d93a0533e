"""``mpcc-testbed tune`` (issue 18): tune files, the objective, a smoke tune and its resume,
parameter overlays (``--params``, a tune's best.toml) and named study variants.

The smoke tune runs its trials with the closed-loop fakes (tests/study_fakes.py), so a trial
takes milliseconds; two tests build the real controller (from the compiled code cache).
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
import study_fakes

from scenarios.cli import main as cli_main
from scenarios.scenario import load
from scenarios.studies.params_overlay import (
    OverlayError,
    apply_overlay,
    format_overlay,
    load_overlay,
)
from scenarios.studies.study_file import StudyError, load_study
from scenarios.studies.tuning import (
    SECONDARY_CAP,
    TuneError,
    compiled_keys,
    load_tune,
    parse_tune,
    run_tune,
    score,
)

ROOT = Path(__file__).resolve().parents[1]
TUNING = ROOT / "scenarios" / "tuning"
STUDIES = ROOT / "scenarios" / "studies"

# A 3 s straight with an obstacle 30 m ahead, 2.3-3 m aside: the fake car holds y = 0 and
# clears it by 0.4-1.1 m (radius 1 m, footprint half-width 0.9 m).
LANE = """
name = "lane"
duration_s = 3.0
[road]
width_m = 8.0
[road.reference]
s_m = [0.0, 100.0]
curvature_per_m = [0.0, 0.0]
[start]
speed_mps = 20.0
[target]
speed_mps = 20.0
[plant]
friction = 0.95
[[obstacles]]
x_m = 30.0
y_m = 2.5
radius_m = 1.0
"""
TRAIN = """
name = "smoke_train"
scenario = "lane.toml"
variants = ["tv-ca"]
samples = 2
seed = 3
[factors]
"start.speed_mps" = { uniform = [18.0, 22.0] }
"obstacles[0].y_m" = { uniform = [2.3, 3.0] }
"""
TUNE = """
name = "smoke"
variant = "tv-ca"
trials = 3
seed = 1
objective = "obstacles"
training = "train.toml"
[space]
"cost.contouring_weight" = { log_uniform = [1.0, 10.0] }
"priority.obstacle_safety_distance_m" = { uniform = [0.2, 1.0] }
"""


def write_tune(tmp_path: Path, tune: str = TUNE) -> Path:
    (tmp_path / "lane.toml").write_text(LANE)
    (tmp_path / "train.toml").write_text(TRAIN)
    path = tmp_path / "tune.toml"
    path.write_text(tune)
    return path


def test_a_smoke_tune_writes_its_outputs_and_resume_redoes_no_trial(tmp_path) -> None:
    import optuna

    spec = load_tune(write_tune(tmp_path))
    out = tmp_path / "out"
    first = run_tune(spec, out, loop_kwargs=study_fakes.LOOP_KWARGS, log=lambda m: None)
    assert first.ran_trials == 3
    summary = json.loads((out / "tune.json").read_text())
    assert summary["budget"] == summary["budget_used"] == 3
    assert summary["runs"] == 6  # 3 trials x 2 training samples
    assert [t["state"] for t in summary["trials"]] == ["COMPLETE"] * 3
    assert summary["trials"][0]["base"] is True  # trial 0: the shipped values
    assert summary["trials"][0]["params"] == {
        "cost.contouring_weight": 4.0,
        "priority.obstacle_safety_distance_m": 0.5,
    }
    for t in summary["trials"]:
        assert set(t["params"]) == {p.key for p in spec.space}
        assert t["n"] == 2 and t["successes"] == 2  # the fake car clears every sample
        # the clearance term from each run's summary: 0.4-1.1 m, saturating at 0.5 m
        assert 0.9 * SECONDARY_CAP < t["secondary"] <= SECONDARY_CAP
        assert t["objective"] == pytest.approx((t["successes"] + t["secondary"]) / t["n"])
        assert (out / t["dir"] / "runs.parquet").is_file()
    best = summary["best"]
    assert best["objective"] == max(t["objective"] for t in summary["trials"])
    overlay = load_overlay(out / "best.toml")  # a valid --params file ...
    assert overlay == best["overlay"]
    assert overlay["cost"]["contouring_weight"] == best["params"]["cost.contouring_weight"]
    assert "mpcc-testbed tune" in (out / "best.toml").read_text()  # ... that says where from
    for png in ("history.png", "importances.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    storage = f"sqlite:///{out / 'tune.sqlite3'}"
    assert len(optuna.load_study(study_name="smoke", storage=storage).trials) == 3

    rows_before = {p: p.stat().st_mtime_ns for p in (out / "trials").glob("*/runs/*.json")}
    again = run_tune(spec, out, resume=True, loop_kwargs=study_fakes.LOOP_KWARGS)
    assert again.ran_trials == 0
    more = run_tune(spec, out, resume=True, trials=4, loop_kwargs=study_fakes.LOOP_KWARGS)
    assert more.ran_trials == 1
    assert more.summary["budget_used"] == 4
    # the finished trials' runs were not run again
    assert all(p.stat().st_mtime_ns == t for p, t in rows_before.items())
    with pytest.raises(TuneError, match="--resume"):
        run_tune(spec, out, loop_kwargs=study_fakes.LOOP_KWARGS)


def test_a_tune_on_several_training_studies_scores_their_union(tmp_path) -> None:
    """``training`` as a list: every trial runs each study into its own subdirectory and the
    objective counts all their runs; a bad list is a clear error."""
    path = write_tune(
        tmp_path,
        TUNE.replace('training = "train.toml"', 'training = ["train.toml", "train2.toml"]'),
    )
    (tmp_path / "train2.toml").write_text(
        TRAIN.replace('name = "smoke_train"', 'name = "smoke_train2"').replace(
            "samples = 2", "samples = 3"
        )
    )
    spec = load_tune(path)
    assert spec.training_samples == 5 and len(spec.training_studies) == 2
    out = tmp_path / "out"
    summary = run_tune(spec, out, trials=2, loop_kwargs=study_fakes.LOOP_KWARGS).summary
    assert summary["runs"] == 10 and summary["training_samples"] == 5
    for t in summary["trials"]:
        assert t["n"] == 5
        for name, n in (("smoke_train", 2), ("smoke_train2", 3)):
            assert len(list((out / t["dir"] / name / "runs").glob("*.json"))) == n
    # a single study keeps the single-study digest and layout (the shipped tunes' resume)
    (tmp_path / "one").mkdir()
    assert "more_training" not in load_tune(write_tune(tmp_path / "one")).to_dict()
    for training, words in (
        ("[]", "empty list"),
        ('["train.toml", "train.toml"]', "share a name"),
        ('["train.toml", "nope.toml"]', "training[1]: no such file"),
    ):
        bad = tmp_path / "bad.toml"
        bad.write_text(TUNE.replace('training = "train.toml"', f"training = {training}"))
        with pytest.raises(TuneError, match=re.escape(words)):
            load_tune(bad)


def test_a_trial_cut_short_is_retried_with_its_values_and_keeps_its_runs(tmp_path) -> None:
    import optuna

    spec = load_tune(write_tune(tmp_path))
    out = tmp_path / "out"
    run_tune(spec, out, trials=2, loop_kwargs=study_fakes.LOOP_KWARGS, log=lambda m: None)
    storage = f"sqlite:///{out / 'tune.sqlite3'}"
    study = optuna.load_study(study_name="smoke", storage=storage)
    done = study.trials[1]
    # a tune killed mid-trial leaves a RUNNING trial (here: with trial 1's values, whose runs
    # are on disk)
    study.enqueue_trial(done.params)
    killed = study.ask()
    assert {p.key: p.suggest(killed) for p in spec.space} == done.params
    runs = sorted((out / "trials").glob("*/runs/*.json"))
    result = run_tune(spec, out, resume=True, trials=3, loop_kwargs=study_fakes.LOOP_KWARGS)
    states = [t["state"] for t in result.summary["trials"]]
    assert states == ["COMPLETE", "COMPLETE", "FAIL", "COMPLETE"]
    retry = result.summary["trials"][3]
    assert retry["retry_of"] == killed.number and retry["params"] == done.params
    assert retry["dir"] == result.summary["trials"][1]["dir"]  # found its runs ...
    assert sorted((out / "trials").glob("*/runs/*.json")) == runs  # ... and ran none again


def test_the_objective_puts_successes_first() -> None:
    def row(outcome, clearance):
        return {"outcome": outcome, "min_clearance_m": [clearance, 2.0]}

    one_success = score([row("cleared", 0.0), row("collision", -1.0)], "obstacles")
    best_failures = score([row("collision", 0.5), row("left_road", 0.5)], "obstacles")
    assert one_success.successes == 1 and best_failures.successes == 0
    assert best_failures.secondary == pytest.approx(SECONDARY_CAP)  # the term's bound
    assert one_success.objective > best_failures.objective
    # within equal successes the margin decides, saturating at 0.5 m
    wide = score([row("cleared", 3.0)], "obstacles")
    assert wide.objective == pytest.approx(score([row("cleared", 0.5)], "obstacles").objective)
    assert wide.objective > score([row("cleared", 0.1)], "obstacles").objective
    # tracking: 0.2 m RMS and 3 deg peak sideslip give 1 / (1 + 1 + 1)
    tracked = score(
        [{"outcome": "cleared", "rms_lateral_offset_m": 0.2, "peak_sideslip_deg": 3.0}],
        "tracking",
    )
    assert tracked.objective == pytest.approx(1.0 + SECONDARY_CAP / 3.0)
    error_row = score([{"outcome": "error"}], "tracking")
    assert error_row.objective == 0.0


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ("trialz = 3\n", "trialz: unknown key"),
        ("[space.x]\n", "space"),
        (
            TUNE.replace("log_uniform = [1.0, 10.0]", "log_uniform = [10.0, 1.0]"),
            "needs low < high",
        ),
        (TUNE.replace("log_uniform = [1.0, 10.0]", "log_uniform = [0.0, 1.0]"), "low > 0"),
        (TUNE.replace("log_uniform = [1.0, 10.0]", "gauss = [1.0, 10.0]"), "unknown distribution"),
        (TUNE.replace("cost.contouring_weight", "cost.contouring_wieght"), "contouring_wieght"),
        (TUNE.replace("[0.2, 1.0]", "[-1.0, 1.0]"), "obstacle_safety_distance_m"),
        (TUNE.replace('"train.toml"', '"missing.toml"'), "training: no such file"),
        (TUNE.replace('variant = "tv-ca"', 'variant = "tv-cb"'), "variant: must be one of"),
        (TUNE.replace('objective = "obstacles"', 'objective = "fast"'), "objective"),
        (TUNE.replace("trials = 3", "trials = 0"), "trials"),
    ],
)
def test_a_bad_tune_file_is_a_clear_error_and_exit_2(tmp_path, capsys, change, words) -> None:
    text = change if change.startswith("\nname") else TUNE.replace("[space]", change + "[space]")
    path = write_tune(tmp_path, text)
    with pytest.raises(TuneError, match=words.replace("[", r"\[")):
        load_tune(path)
    assert cli_main(["tune", str(path), "--out", str(tmp_path / "o")]) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_compiled_key_in_the_space_warns(tmp_path, capsys) -> None:
    text = TUNE.replace(
        "[space]", '[space]\n"limits.wheel_force_max_N" = { uniform = [3000.0, 3600.0] }'
    )
    spec = load_tune(write_tune(tmp_path, text))
    assert compiled_keys(spec) == ["limits.wheel_force_max_N"]  # the weights are runtime
    (tmp_path / "file").write_text("")  # an --out that cannot be a directory: stops before runs
    assert cli_main(["tune", str(tmp_path / "tune.toml"), "--out", str(tmp_path / "file")]) == 2
    err = capsys.readouterr().err
    assert "limits.wheel_force_max_N" in err and "builds the controller anew" in err


def test_the_shipped_tune_files_load_with_equal_budgets() -> None:
    specs = {p.stem: load_tune(p) for p in sorted(TUNING.glob("*-stage1.toml"))}
    for p in sorted(TUNING.glob("*-stage2.toml")):  # their base is stage 1's output: stand in
        data = tomllib.loads(p.read_text())
        data.pop("base")
        training = data["training"]
        resolved = [str((p.parent / t).resolve()) for t in np.atleast_1d(training)]
        data["training"] = resolved if isinstance(training, list) else resolved[0]
        specs[p.stem] = parse_tune(data)
    assert set(specs) == {f"{v}-stage{s}" for v in ("tv-ca", "notv-ca") for s in (1, 2)}
    for stage in (1, 2):
        tv, notv = specs[f"tv-ca-stage{stage}"], specs[f"notv-ca-stage{stage}"]
        assert tv.trials == notv.trials and tv.seed == notv.seed
        assert [t.digest() for t in tv.training_studies] == [
            t.digest() for t in notv.training_studies
        ]
        assert tv.objective == notv.objective == ("tracking", "obstacles")[stage - 1]
        assert {p.key for p in notv.space} <= {p.key for p in tv.space}
    # the stage-2 training set and the held-out test study share no sample and differ in range
    train = load_study(STUDIES / "train_obstacles.toml")
    test = load_study(STUDIES / "test_obstacles.toml")
    assert train.seed != test.seed
    assert {f.path: f.args for f in train.factors} != {f.path: f.args for f in test.factors}


def test_the_evaluation_study_is_the_test_study_with_named_variants(tmp_path) -> None:
    (tmp_path / "tuned").mkdir()
    for v in ("tv-ca", "notv-ca"):
        weight = 0.1 if v == "tv-ca" else 0.2
        (tmp_path / "tuned" / f"{v}-stage2.toml").write_text(
            f"[cost]\nvelocity_weight = {weight}\n"
        )
    (tmp_path / "test_tuned.toml").write_text((TUNING / "test_tuned.toml").read_text())
    study = load_study(tmp_path / "test_tuned.toml")
    test = load_study(STUDIES / "test_obstacles.toml")
    assert [f.to_dict() for f in study.factors] == [f.to_dict() for f in test.factors]
    assert (study.seed, study.n_samples) == (test.seed, test.n_samples)
    assert study.values(5) == test.values(5)  # the same samples
    shared = study.scenario(5, "notv-ca/tv-ca-weights")
    own = study.scenario(5, "notv-ca/own-weights")
    assert shared.controller.variant == own.controller.variant == "notv-ca"
    assert shared.controller.overrides["cost"]["velocity_weight"] == 0.1
    assert own.controller.overrides["cost"]["velocity_weight"] == 0.2
    assert "cost" not in study.scenario(5, "notv-ca").controller.overrides


def test_the_tuned_robustness_study_has_the_robustness_studys_samples() -> None:
    """test_robustness.toml is compared sample by sample with robustness.toml's shipped
    variants (docs/studies.md): the same factors, seed and samples, so the same draws."""
    study = load_study(TUNING / "test_robustness.toml")
    shipped = load_study(STUDIES / "robustness.toml")
    assert [f.to_dict() for f in study.factors] == [f.to_dict() for f in shipped.factors]
    assert (study.seed, study.n_samples) == (shipped.seed, shipped.n_samples)
    assert study.values(17) == shipped.values(17)
    tuned = study.scenario(17, "tv-ca/tuned")
    assert tuned.controller.variant == "tv-ca" and "priority" in tuned.controller.overrides


def test_named_variants_run_paired_in_one_study(tmp_path) -> None:
    from scenarios.studies.engine import run_study

    (tmp_path / "w.toml").write_text("[cost]\nvelocity_weight = 0.1\n")
    (tmp_path / "lane.toml").write_text(LANE)
    (tmp_path / "s.toml").write_text(
        TRAIN.replace(
            'variants = ["tv-ca"]',
            'variants = ["tv-ca", {name = "notv-ca/tv-ca-weights", controller = "notv-ca", '
            'params = "w.toml"}]',
        )
    )
    study = load_study(tmp_path / "s.toml")
    assert study.variants == ("tv-ca", "notv-ca/tv-ca-weights")
    result = run_study(study, tmp_path / "o", loop_kwargs=study_fakes.LOOP_KWARGS)
    assert {r["variant"] for r in result.rows} == set(study.variants)
    (pair,) = result.stats["paired"]  # McNemar across the named variants
    assert (pair["a"], pair["b"]) == study.variants
    assert pair["n_pairs"] == 2
    assert (tmp_path / "o" / "runs" / "00000-notv-ca+tv-ca-weights.json").is_file()


@pytest.mark.parametrize(
    ("entry", "words"),
    [
        ('{name = "x", controller = "tv-cb"}', "controller: must be one of"),
        ('{name = "x", controller = "tv-ca", params = "nope.toml"}', "cannot read"),
        ('{name = "x", controller = "tv-ca", colour = 1}', "colour: unknown key"),
        ('{name = "../x", controller = "tv-ca"}', "name: must be"),
        ('{name = "x", controller = "tv-ca", params = "bad.toml"}', "unknown key cost.weight"),
    ],
)
def test_a_bad_named_variant_is_a_clear_error(tmp_path, entry, words) -> None:
    (tmp_path / "lane.toml").write_text(LANE)
    (tmp_path / "bad.toml").write_text("[cost]\nweight = 1.0\n")
    text = TRAIN.replace('variants = ["tv-ca"]', f"variants = [{entry}]")
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(StudyError, match=words):
        load_study(tmp_path / "s.toml")


def test_an_overlay_round_trips_and_names_a_bad_key(tmp_path) -> None:
    overlay = {"priority": {"obstacle_safety_distance_m": 0.7}, "cost": {"lag_weight": 3.5e-5}}
    path = tmp_path / "o.toml"
    path.write_text(format_overlay(overlay, "a header\nsecond line"))
    assert load_overlay(path) == overlay
    assert path.read_text().startswith("# a header\n# second line\n\n[cost]")  # params order
    path.write_text("[cost]\nlag_wieght = 1.0\n")
    with pytest.raises(OverlayError, match=r"o.toml: unknown key cost.lag_wieght"):
        load_overlay(path)
    path.write_text("[priority]\nobstacle_safety_distance_m = -1.0\n")
    with pytest.raises(OverlayError, match="obstacle_safety_distance_m"):
        load_overlay(path)


def test_a_tuned_overlay_loads_and_changes_the_controllers_weights(tmp_path) -> None:
    from scenarios.controllers.mpcc_adapter import make_mpcc

    path = tmp_path / "best.toml"
    path.write_text(
        format_overlay({"cost": {"steer_rate_weight": 12.5, "velocity_weight": 0.1}}, "tuned")
    )
    base = load("straight")
    shipped = make_mpcc(base)
    tuned = make_mpcc(apply_overlay(base, load_overlay(path)))
    assert tuned.params.cost.steer_rate_weight == 12.5 != shipped.params.cost.steer_rate_weight
    assert tuned.params.cost.velocity_weight == 0.1
    assert tuned.params.cost.lag_weight == shipped.params.cost.lag_weight  # the rest kept
    assert tuned.param_hash != shipped.param_hash
    assert tuned.problem_hash == shipped.problem_hash  # runtime weights: the same build


def test_run_with_params_reaches_the_controller_and_rejects_a_bad_key(tmp_path, capsys) -> None:
    from mpcc.params import load_params

    bad = tmp_path / "bad.toml"
    bad.write_text("[cost]\nsteer_rate_wieght = 1.0\n")
    out = tmp_path / "run"
    assert cli_main(["run", "straight", "--params", str(bad), "--out", str(out)]) == 2
    assert "steer_rate_wieght" in capsys.readouterr().err
    assert not out.exists()
    good = tmp_path / "good.toml"
    good.write_text("[cost]\nsteer_rate_weight = 500.0\n")
    argv = ["run", "straight", "--params", str(good), "--out", str(out), "--no-progress"]
    assert cli_main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    expected = load_params(overrides={"cost": {"steer_rate_weight": 500.0}}).hash()
    assert summary["provenance"]["controller_param_hash"] == expected


@pytest.mark.parametrize("command", [["reproduce"], ["study", "dlc_speed_gap"]])
def test_params_with_a_bad_key_stops_reproduce_and_study(tmp_path, capsys, command) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[priority]\nobstacle_peak_wieght = 1.0\n")
    out = tmp_path / "o"
    assert cli_main([*command, "--params", str(bad), "--out", str(out)]) == 2
    assert "obstacle_peak_wieght" in capsys.readouterr().err
    assert not out.exists()


def test_a_tune_on_a_two_worker_dask_cluster_gives_the_local_trials(tmp_path) -> None:
    spec = load_tune(write_tune(tmp_path))
    local = run_tune(spec, tmp_path / "local", jobs=2, loop_kwargs=study_fakes.LOOP_KWARGS)
    dask = run_tune(
        spec, tmp_path / "dask", executor="dask", jobs=2, loop_kwargs=study_fakes.LOOP_KWARGS
    )

    def trials(result):
        return [(t["params"], t["objective"]) for t in result.summary["trials"]]

    assert trials(dask) == trials(local)
