"""The regression fitter: the paper's closed forms, recovery of known maps, model choice by
cross-validation, robustness (gross labels, dead sensors, NaN labels, weights), 18-sensor DIP
ratios, and the profile it writes (validated by the profile module, applied by the Mapper)."""

from __future__ import annotations

import numpy as np
import pytest

from handeyed.calibration.fit import (
    FitData,
    fit_joint,
    fit_linear2_paper,
    fit_linear_paper,
    fit_profile,
    profile_for_model,
)
from handeyed.calibration.fit_models import feature_map
from handeyed.calibration.fit_synthetic import synthetic_fit_data
from handeyed.errors import CalibrationError
from handeyed.hand import JOINT_INDEX, JOINT_NAMES, SENSORS_22

FLEXION = ("thumb_mcp", "thumb_ip", "index_mcp", "index_pip", "middle_mcp", "middle_pip",
           "ring_mcp", "ring_pip", "pinky_mcp", "pinky_pip")  # fmt: skip


@pytest.fixture(scope="module")
def linear_fit():
    data, truth = synthetic_fit_data(300, seed=3, curvature=0.0, coupling=0.0)
    return data, truth, fit_profile(data)


@pytest.fixture(scope="module")
def curved_fit():
    data, truth = synthetic_fit_data(300, seed=4, curvature=0.4, coupling=0.0)
    return data, truth, fit_profile(data)


@pytest.fixture(scope="module")
def coupled_fit():
    data, truth = synthetic_fit_data(300, seed=5, curvature=0.0, coupling=1.0)
    return data, truth, fit_profile(data)


# --- the paper's closed forms --------------------------------------------------------------------


def test_eqs_7_8_agree_with_lstsq_on_centred_data():
    rng = np.random.default_rng(0)
    big_x = rng.uniform(40, 220, 50)
    big_y = -0.9 + 0.012 * big_x + rng.normal(0, 0.02, 50)
    alpha, beta = fit_linear_paper(big_x, big_y)
    x, y = big_x - big_x.mean(), big_y - big_y.mean()
    (beta_ls,), *_ = np.linalg.lstsq(x[:, None], y, rcond=None)
    assert beta == pytest.approx(beta_ls, abs=1e-9)
    assert alpha == pytest.approx(big_y.mean() - beta_ls * big_x.mean(), abs=1e-9)
    # and the same line as an uncentred fit with an intercept column
    sol, *_ = np.linalg.lstsq(np.column_stack([np.ones(50), big_x]), big_y, rcond=None)
    assert (alpha, beta) == pytest.approx(tuple(sol), abs=1e-9)


def test_eqs_13_15_agree_with_lstsq_on_centred_data():
    rng = np.random.default_rng(1)
    big_x = rng.uniform(40, 220, 60)
    big_z = 0.4 * big_x + rng.uniform(20, 120, 60)  # correlated, as the thumb sensors are
    big_y = 0.3 + 0.01 * big_x - 0.004 * big_z + rng.normal(0, 0.02, 60)
    alpha, beta, gamma = fit_linear2_paper(big_x, big_z, big_y)
    x, z, y = big_x - big_x.mean(), big_z - big_z.mean(), big_y - big_y.mean()
    (b_ls, g_ls), *_ = np.linalg.lstsq(np.column_stack([x, z]), y, rcond=None)
    assert (beta, gamma) == pytest.approx((b_ls, g_ls), abs=1e-9)
    expect = big_y.mean() - b_ls * big_x.mean() - g_ls * big_z.mean()
    assert alpha == pytest.approx(expect, abs=1e-9)


def test_paper_forms_refuse_degenerate_sensors():
    with pytest.raises(CalibrationError, match="did not vary"):
        fit_linear_paper(np.full(10, 128.0), np.linspace(0, 1, 10))
    x = np.linspace(50, 200, 10)
    with pytest.raises(CalibrationError, match="moved together"):
        fit_linear2_paper(x, 2 * x + 3, np.linspace(0, 1, 10))


def test_fit_joint_linear_models_are_the_paper_and_the_engine_agrees():
    rng = np.random.default_rng(2)
    x = rng.uniform(30, 230, (80, 2))
    y = 0.2 + x @ np.array([0.011, -0.005]) + rng.normal(0, 0.01, 80)
    a1, c1 = fit_joint("linear", x[:, 0], y)
    assert (a1, c1[0]) == pytest.approx(fit_linear_paper(x[:, 0], y), abs=1e-12)
    a2, c2 = fit_joint("linear2", x, y)
    assert (a2, *c2) == pytest.approx(fit_linear2_paper(x[:, 0], x[:, 1], y), abs=1e-12)
    # with weights the standardised engine runs; uniform weights give the same line
    aw, cw = fit_joint("linear2", x, y, np.full(80, 0.5))
    assert (aw, *cw) == pytest.approx((a2, *c2), abs=1e-9)


def test_weighted_linear_matches_weighted_lstsq():
    rng = np.random.default_rng(3)
    x = rng.uniform(30, 230, 60)
    y = -0.5 + 0.01 * x + rng.normal(0, 0.05, 60)
    w = rng.uniform(0.1, 1.0, 60)
    a, c = fit_joint("linear", x, y, w)
    design = np.column_stack([np.ones(60), x]) * np.sqrt(w)[:, None]
    sol, *_ = np.linalg.lstsq(design, y * np.sqrt(w), rcond=None)
    assert (a, c[0]) == pytest.approx(tuple(sol), abs=1e-9)


def test_fit_joint_rejects_bad_arguments():
    x = np.ones((5, 2))
    with pytest.raises(CalibrationError, match="takes 1 sensor"):
        fit_joint("linear", x, np.zeros(5))
    with pytest.raises(CalibrationError, match="unknown model"):
        fit_joint("spline", x, np.zeros(5))


# --- recovery of known maps ----------------------------------------------------------------------


def test_ridge_recovers_a_cross_coupled_linear_map():
    rng = np.random.default_rng(4)
    x = rng.uniform(20, 230, (400, 22))
    true = np.zeros(22)
    true[[4, 7, 10, 11, 14]] = [0.004, -0.003, 0.006, 0.002, -0.005]
    y = -0.3 + x @ true + rng.normal(0, np.radians(0.2), 400)
    intercept, coef = fit_joint("ridge", x, y)
    assert coef == pytest.approx(true, abs=2e-4)
    assert intercept == pytest.approx(-0.3, abs=0.05)


def test_poly_recovers_a_quadratic_cross_coupled_map():
    rng = np.random.default_rng(5)
    x = rng.uniform(20, 230, (400, 3))
    phi = feature_map(x, "quadratic")  # x0 x1 x2 x0² x0x1 x0x2 x1² x1x2 x2²
    true = np.array([0.012, 0.002, -0.001, -2e-5, 1e-5, 0.0, 0.0, 0.0, 0.0])
    y = 0.1 + phi @ true + rng.normal(0, np.radians(0.2), 400)
    intercept, coef = fit_joint("poly", x, y)
    pred = intercept + phi @ coef
    assert np.degrees(np.sqrt(np.mean((pred - (0.1 + phi @ true)) ** 2))) < 0.1
    assert coef[3:5] == pytest.approx(true[3:5], abs=2e-6)


def test_feature_map_matches_the_profile_modules_expansion():
    profile = pytest.importorskip("handeyed.profile.format")
    x = np.arange(12.0).reshape(3, 4) + 1
    for features in ("linear", "quadratic"):
        ours = feature_map(x, features)
        theirs = np.array([profile.expand_features(features, row) for row in x])
        np.testing.assert_array_equal(ours, theirs.reshape(ours.shape))


# --- model choice by cross-validation ------------------------------------------------------------


def test_linear_data_keeps_the_paper_models(linear_fit):
    _, _, result = linear_fit
    for joint in (*FLEXION, "index_dip", "pinky_dip"):
        assert result.chosen[joint] == "linear", joint
    # the thumb sensors mix TM flexion and abduction: two sensors, the paper's one-to-two map
    assert result.chosen["thumb_tm_flex"] == result.chosen["thumb_tm_abd"] == "linear2"
    assert result.fit_of("index_mcp").cv_rmse_deg < 1.0  # label noise is 0.5°


def test_curved_data_picks_poly(curved_fit):
    _, _, result = curved_fit
    for joint in FLEXION:
        assert result.chosen[joint] == "poly", joint
        assert result.fit_of(joint).cv_rmse_deg < 0.5 * result.fit_of(joint, "linear").cv_rmse_deg


def test_cross_coupled_data_picks_a_many_to_many_model(coupled_fit):
    _, _, result = coupled_fit
    for joint in ("thumb_tm_abd", "index_abd", "ring_abd", "pinky_abd", "pinky_cmc"):
        paper = result.fit_of(joint, result.paper[joint])
        assert result.chosen[joint] in ("coupled", "ridge", "poly"), joint
        assert result.fit_of(joint).cv_rmse_deg < 0.6 * paper.cv_rmse_deg, joint
    # flexion sensors have no cross-talk in this data: they stay linear
    assert result.chosen["middle_mcp"] == "linear"


def test_fit_is_deterministic_for_a_seed():
    data, _ = synthetic_fit_data(120, seed=6, curvature=0.2, coupling=0.5)
    a, b = fit_profile(data, seed=9), fit_profile(data, seed=9)
    assert a.chosen == b.chosen
    assert a.profile["joints"] == b.profile["joints"]
    assert a.profile["id"] == b.profile["id"]


# --- robustness ----------------------------------------------------------------------------------


def test_gross_labels_are_excluded_and_reported():
    data, truth = synthetic_fit_data(300, seed=7, curvature=0.3, coupling=1.0, outliers=8)
    result = fit_profile(data)
    assert {i for i, _ in result.excluded_captures} == {i for i, _ in truth.outliers}
    for capture, joint in truth.outliers:
        reason = dict(result.excluded_captures)[capture]
        assert joint in reason and "gross" in reason
    # excluding them gives the fit of clean labels
    clean = FitData(data.sensors, data.counts, truth.angles, glove_model=data.glove_model)
    clean_fit = fit_profile(clean, models=("poly",))
    for _, joint in truth.outliers:
        got = result.fit_of(joint, "poly").cv_rmse_deg
        assert got < clean_fit.fit_of(joint, "poly").cv_rmse_deg + 1.5, joint


def test_a_capture_with_mostly_gross_labels_is_excluded_whole():
    data, truth = synthetic_fit_data(200, seed=8)
    angles = data.angles.copy()
    angles[17, :23] += np.radians(30.0)  # the subject held a different pose than prompted
    bad = FitData(data.sensors, data.counts, angles, glove_model=data.glove_model)
    result = fit_profile(bad, models=("linear", "linear2", "ridge"))
    reasons = dict(result.excluded_captures)
    assert reasons[17].startswith("whole capture")
    assert all(fit.n == 199 for fit in result.per_model["ridge"].values())


def test_dead_sensors_are_detected_and_never_used():
    data, _ = synthetic_fit_data(200, seed=9, dead={"index_pip": 255, "ring_mcp": 97})
    result = fit_profile(data)
    dead = dict(result.dead_sensors)
    assert set(dead) == {"index_pip", "ring_mcp"}
    assert "high rail" in dead["index_pip"] and "did not move" in dead["ring_mcp"]
    for fits in result.per_model.values():
        for joint, fit in fits.items():
            assert not set(fit.sensors) & set(dead), joint
    # a joint whose only paper sensor is dead is implied by the rest of the hand
    assert result.paper["index_pip"] == result.chosen["index_pip"] == "implied"
    assert "faulty" in result.notes["index_pip"]
    assert result.fit_of("index_pip").cv_rmse_deg < 8.0  # DIP and MCP still tell a lot


def test_dead_sensor_on_a_rail_at_one_is_detected():
    data, _ = synthetic_fit_data(60, seed=10, dead={"palm_arch": 1})
    assert "palm_arch" in dict(fit_profile(data, models=("linear",)).dead_sensors)


def test_nan_labels_are_skipped_per_joint():
    data, _ = synthetic_fit_data(150, seed=11)
    angles = data.angles.copy()
    angles[::3, JOINT_INDEX["index_mcp"]] = np.nan
    angles[:, JOINT_INDEX["wrist_yaw"]] = np.nan  # never measured
    result = fit_profile(FitData(data.sensors, data.counts, angles))
    assert result.fit_of("index_mcp").n == 100
    assert result.fit_of("middle_mcp").n == 150
    # never measured: the population prior alone, i.e. the generic map, with its spread
    from handeyed.profile import load_generic_profile

    generic = load_generic_profile("cg2-22").joints["wrist_yaw"]
    entry = result.profile["joints"]["wrist_yaw"]
    assert entry["fit"]["n"] == 0 and entry["sensors"] == list(generic.sensors)
    assert entry["intercept"] == pytest.approx(generic.intercept, abs=1e-12)
    assert entry["coef"] == pytest.approx(generic.coef, abs=1e-15)
    assert entry["fit"]["sd_deg"] > 5.0


def test_confidence_weights_are_honoured():
    data, truth = synthetic_fit_data(200, seed=12)
    angles = data.angles.copy()
    weights = np.ones_like(angles)
    j = JOINT_INDEX["middle_pip"]
    angles[:100, j] += np.radians(12.0)  # a biased half, which vision marked as unsure
    weights[:100, j] = 1e-4
    result = fit_profile(FitData(data.sensors, data.counts, angles, weights))
    fit = result.fit_of("middle_pip", "linear")
    col = data.sensors.index("middle_pip")
    pred = fit.intercept + fit.coef[0] * data.counts[:, col]
    assert np.degrees(np.sqrt(np.mean((pred - truth.angles[:, j]) ** 2))) < 1.5
    # weight 0 means "not measured"
    weights[:100, j] = 0.0
    assert (
        fit_profile(FitData(data.sensors, data.counts, angles, weights)).fit_of("middle_pip").n
        == 100
    )


def test_18_sensor_dip_ratio_is_fitted_from_labels():
    ratios = {"index": 0.55, "middle": 0.74, "ring": 0.66, "pinky": 0.6}
    data, _ = synthetic_fit_data(200, seed=13, glove="cg2-18", dip_ratio=ratios)
    result = fit_profile(data)
    for finger, r in ratios.items():
        assert result.dip_ratio[finger] == pytest.approx(r, abs=0.02)
        entry = result.profile["joints"][f"{finger}_dip"]
        assert entry["model"] == "ratio" and entry["sensors"] == [] and entry["coef"] == []
        assert entry["fit"]["n"] == 200
    assert result.profile["dip_ratio"] == pytest.approx(result.dip_ratio)


def test_18_sensor_dip_ratio_defaults_to_two_thirds_without_labels():
    data, _ = synthetic_fit_data(80, seed=14, glove="cg2-18")
    angles = data.angles.copy()
    for finger in ("index", "middle", "ring", "pinky"):
        angles[:, JOINT_INDEX[f"{finger}_dip"]] = np.nan
    result = fit_profile(FitData(data.sensors, data.counts, angles, glove_model="cg2-18"))
    assert result.dip_ratio == pytest.approx(dict.fromkeys(result.dip_ratio, 2 / 3))
    assert "default" in result.notes["index_dip"]


# --- the profile it writes -----------------------------------------------------------------------


def _predict(entry: dict, counts: np.ndarray, sensors: tuple[str, ...]) -> np.ndarray:
    x = counts[:, [sensors.index(s) for s in entry["sensors"]]]
    return entry["gain"] * (entry["intercept"] + feature_map(x, entry["features"]) @ entry["coef"])


def test_profile_validates_and_the_mapper_reproduces_the_fit(curved_fit):
    profile_mod = pytest.importorskip("handeyed.profile.format")
    from handeyed.profile.mapper import Mapper

    data, truth, result = curved_fit
    prof = profile_mod.Profile.from_dict(result.profile, "fit")
    mapper = Mapper.from_profile(prof, data.sensors, bits=8)
    mapped = mapper.map_batch(data.counts)
    for name, entry in result.profile["joints"].items():
        if entry["model"] != "ratio":
            expect = _predict(entry, data.counts, data.sensors)
            np.testing.assert_allclose(mapped[:, JOINT_INDEX[name]], expect, atol=1e-9)
    err = np.degrees(mapped[:, :23] - truth.angles[:, :23])
    assert np.sqrt(np.mean(err**2)) < 2.0
    for model in ("paper", "ridge", "poly"):
        one = profile_for_model(result, model)
        assert isinstance(one, profile_mod.Profile)  # validated
        used = {e.model for e in one.joints.values()}
        if model == "paper":
            assert used == {"linear", "linear2"}
        else:
            assert used == {model}


def test_profile_format_fields(linear_fit):
    data, _, result = linear_fit
    p = result.profile
    assert p["format"] == "handeyed.calibration" and p["version"] == 1
    glove = {"model": "cg2-22", "sensors": list(SENSORS_22), "hand": "right", "bits": 8}
    assert p["glove"] == glove
    assert p["created"].endswith("Z") and p["subject"] == data.subject
    assert set(p["joints"]) == set(JOINT_NAMES)
    entry = p["joints"]["index_mcp"]
    assert entry["sensors"] == ["index_mcp"] and len(entry["coef"]) == 1
    assert set(entry["fit"]) == {"n", "rmse_deg", "r2", "cv_rmse_deg", "sd_deg", "noise_deg"}


def test_choose_paper_gives_the_paper_models(linear_fit):
    data, _, _ = linear_fit
    result = fit_profile(data, choose="paper")
    assert set(result.chosen.values()) == {"linear", "linear2"}


def test_progress_is_reported_per_joint():
    data, _ = synthetic_fit_data(40, seed=15)
    seen: list[tuple[int, int, str]] = []
    fit_profile(data, models=("linear", "linear2"), progress=lambda d, t, j: seen.append((d, t, j)))
    assert [d for d, _, _ in seen] == list(range(1, 26))
    assert {t for _, t, _ in seen} == {25}


def test_bad_fit_data_is_refused_with_the_reason():
    with pytest.raises(CalibrationError, match="counts must be"):
        FitData(SENSORS_22, np.zeros((5, 3)), np.zeros((5, 25)))
    with pytest.raises(CalibrationError, match="angles must be"):
        FitData(SENSORS_22, np.zeros((5, 22)), np.zeros((5, 23)))
    with pytest.raises(CalibrationError, match="unknown sensor"):
        FitData(("elbow",), np.zeros((5, 1)), np.zeros((5, 25)))
    data, _ = synthetic_fit_data(10, seed=16)
    with pytest.raises(CalibrationError, match="unknown model"):
        fit_profile(data, models=("spline",))
    empty = FitData(data.sensors, data.counts, np.full_like(data.angles, np.nan))
    with pytest.raises(CalibrationError, match="no joint could be fitted"):
        fit_profile(empty)


# --- the report ----------------------------------------------------------------------------------


def test_report_text_names_joints_models_exclusions_and_dead_sensors():
    from handeyed.calibration.report import format_report

    data, truth = synthetic_fit_data(120, seed=17, coupling=1.0, outliers=3, dead={"wrist_yaw": 90})
    result = fit_profile(data)
    text = format_report(result)
    for joint, model in result.chosen.items():
        assert any(line.startswith(joint) and model in line for line in text.splitlines()), joint
    for capture, _ in truth.outliers:
        assert f"#{capture}:" in text
    assert "wrist_yaw: did not move" in text
    assert "wrist_yaw: paper sensor wrist_yaw faulty: implied by wrist_pitch" in text


def test_plot_report_writes_a_readable_png(tmp_path, curved_fit):
    cv2 = pytest.importorskip("cv2")
    from handeyed.calibration.report import plot_report

    data, _, result = curved_fit
    path = tmp_path / "fit.png"
    plot_report(result, data, path)
    img = cv2.imread(str(path))
    assert img is not None and img.shape[0] > 1000 and img.shape[1] > 1500
    assert img.std() > 20  # drawn, not blank
    with pytest.raises(CalibrationError, match="cannot write"):
        plot_report(result, data, tmp_path / "missing-dir" / "fit.png")


def test_report_says_what_the_stream_does_with_unfitted_joints():
    """Joints the fit leaves out keep the fallback map when the profile has one, else they
    are 0. (Joints merely without labels are fitted: the prior's posterior.)"""
    from handeyed.calibration.refit import with_fallback
    from handeyed.calibration.report import format_report
    from handeyed.profile import Profile, load_generic_profile

    data, _ = synthetic_fit_data(80, seed=5)
    # a model set without palm_arch's joint maps: pinky_cmc has no candidate
    result = fit_profile(data, models=("linear2",))
    assert "pinky_cmc" in dict(result.unfitted)
    bare = format_report(result)
    assert (
        "pinky_cmc: " in bare and "published as 0.0" in bare.split("pinky_cmc: ")[1].splitlines()[0]
    )
    profile = with_fallback(
        Profile.from_dict(result.profile, "fit"), load_generic_profile("cg2-22")
    )
    line = format_report(result, profile).split("pinky_cmc: ")[1].splitlines()[0]
    assert "keeps the map of generic-cg2-22" in line and "published as 0" not in line


def test_rows_of_one_group_are_held_out_together_and_ungrouped_folds_are_unchanged():
    from handeyed.calibration.fit import _fold_ids, _folds

    ranks = _fold_ids(40, 3)
    assert np.array_equal(_folds(ranks, 5), np.argsort(np.argsort(ranks)) % 5)
    groups = np.repeat(np.arange(8), 5)  # 8 seconds of video, 5 frames each
    folds = _folds(_fold_ids(40, 3, groups), 5)
    for g in range(8):
        assert len(set(folds[groups == g])) == 1  # a second of frames stays in one fold
    assert set(folds) == set(range(5))
    assert set(_folds(_fold_ids(6, 3, np.array([0, 0, 0, 1, 1, 1])), 5)) == {0, 1}  # 2 groups


def test_a_richer_models_luck_in_one_second_of_video_does_not_choose_it():
    """Frame by frame the richer map is better on 200 of 2000 frames and level elsewhere: as if
    independent, that is many standard errors; one second of video (its frames move together)
    out of ten is one lucky block, and the one-SE rule over blocks keeps the paper's map."""
    from handeyed.calibration.fit import JointFit, _choose

    def cand(model: str, oof_deg: np.ndarray) -> tuple[JointFit, np.ndarray]:
        fit = JointFit(model, ("palm_arch",), "linear", 0.0, (0.0,), len(oof_deg), 0.0, 0.0, 0.0)
        return fit, np.radians(oof_deg)

    rng = np.random.default_rng(5)
    blocks = np.repeat(np.arange(10), 200)
    shared = rng.normal(0.0, 2.0, 10)[blocks] + rng.normal(0.0, 0.3, 2000)
    paper, richer = shared.copy(), shared.copy()
    richer[blocks == 3] *= 0.6  # better in one block only
    cands = [cand("linear", paper), cand("coupled", richer)]
    w = np.ones(2000)
    assert _choose(cands, w) == 1  # frames as independent: the richer map "wins"
    assert _choose(cands, w, blocks) == 0  # blocks as the unit: within one SE, the paper's


def test_groups_must_be_one_id_per_capture():
    with pytest.raises(CalibrationError, match="groups must be one id per capture"):
        FitData(sensors=("index_mcp",), counts=np.zeros((3, 1)),
                angles=np.zeros((3, len(JOINT_NAMES))), groups=np.zeros(2))  # fmt: skip


def test_a_richer_model_needs_its_labels_to_move_every_sensor_it_reads():
    from handeyed.calibration.fit import _identifiable, _Spec

    rng = np.random.default_rng(0)
    x = rng.uniform(50, 200, (100, 2))
    x[:50, 1] = 120.0 + rng.normal(0, 1, 50)  # sensor b held still while the joint was labelled
    col = {"a": 0, "b": 1}
    spec = _Spec("coupled", ("a", "b"), "linear", ridge=True)
    assert not _identifiable(spec, x, np.arange(50), col)
    assert _identifiable(spec, x, np.arange(50, 100), col)
    assert _identifiable(_Spec("linear", ("a",), "linear", ridge=False), x, np.arange(50), col)


def test_a_cmc_joint_seen_over_little_of_the_arch_keeps_the_arch_sensors_slope():
    # The index CMC moves with the palm arch (0.2 of the pinky CMC): labels over a narrow band
    # of the arch sensor that do not follow it (a label bias the size of that motion) must not
    # flatten its slope to nothing: the arch sensor measures the CMC joints (the synergy), so
    # its slope varies between users as a gain does, not as a cross-coupling, which may be 0.
    from handeyed.profile import load_generic_profile

    data, _ = synthetic_fit_data(400, seed=14)
    arch = data.counts[:, data.sensors.index("palm_arch")]
    lo, hi = np.percentile(arch, [40, 55])
    angles = data.angles.copy()
    j = JOINT_INDEX["index_cmc"]
    band = (arch >= lo) & (arch <= hi)
    rng = np.random.default_rng(14)
    angles[:, j] = np.where(band, np.radians(1.0) + rng.normal(0.0, np.radians(1.0), len(arch)),
                            np.nan)  # fmt: skip
    result = fit_profile(FitData(data.sensors, data.counts, angles), models=("linear",))
    fit = result.fit_of("index_cmc", "linear")
    generic = load_generic_profile("cg2-22").joints["index_cmc"]
    assert band.sum() >= 40 and fit.sensors == generic.sensors == ("palm_arch",)
    assert 0.5 < fit.coef[0] / generic.coef[0] < 1.5
