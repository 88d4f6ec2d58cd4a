"""The population prior, the robust loss, posterior uncertainty and sensor faults of the fitter.

Exact properties of the posterior (handeyed.calibration.fit_prior) on hand-built designs, then
the same properties through fit_profile on synthetic captures, then faulty sensors, the profile
format's new optional fields, and what ``status`` says about them.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json

import numpy as np
import pytest
from running_daemon import running

from handeyed.calibration.fit import FitData, fit_profile
from handeyed.calibration.fit_prior import (
    GAIN_SD_LOG,
    Prior,
    build_prior,
    design_effect,
    posterior,
    sensor_scales,
    to_raw,
)
from handeyed.calibration.fit_synthetic import synthetic_fit_data
from handeyed.calibration.report import format_report
from handeyed.calibration.sensor_faults import find_sensor_faults
from handeyed.errors import CalibrationError
from handeyed.hand import JOINT_INDEX, SENSORS_22
from handeyed.profile import Profile, load_generic_profile
from handeyed.profile.format import expand_features, save_profile
from handeyed.profile.mapper import Mapper

GENERIC = load_generic_profile("cg2-22")


def _line(n: int, seed: int, *, slope: float = 0.016, intercept: float = -1.3,
          noise_deg: float = 1.0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``n`` counts of one flexion sensor over its range and labels of a user whose map is
    ``intercept + slope · counts`` plus Gaussian label noise."""
    rng = np.random.default_rng(seed)
    counts = rng.uniform(60.0, 200.0, (n, 1))
    y = intercept + slope * counts[:, 0] + rng.normal(0.0, np.radians(noise_deg), n)
    return counts, y


def _index_mcp_prior(centre: np.ndarray, features: str = "linear") -> Prior:
    own = GENERIC.joints["index_mcp"]
    return build_prior(("index_mcp",), features, centre, own, sensor_scales(GENERIC.joints), 8)


# --- the posterior, exactly --------------------------------------------------------------------


def test_without_labels_the_posterior_is_the_prior_mean_the_generic_map():
    prior = _index_mcp_prior(np.array([120.0]))
    post = posterior(np.zeros((0, 2)), np.zeros(0), np.zeros(0), prior)
    intercept, coef = to_raw(prior, post.theta)
    own = GENERIC.joints["index_mcp"]
    assert intercept == pytest.approx(own.intercept, abs=1e-12)
    assert coef == pytest.approx(own.coef, abs=1e-15)
    # and its uncertainty is the population's: several degrees
    sd_deg = np.degrees(post.sd(prior.design(np.array([[80.0], [160.0]]))))
    assert np.all(sd_deg > 5.0)


def test_with_many_labels_the_posterior_is_ordinary_least_squares():
    counts, y = _line(20_000, seed=1)
    prior = _index_mcp_prior(counts.mean(axis=0))
    post = posterior(prior.design(counts), y, np.ones(len(y)), prior, robust=False)
    intercept, coef = to_raw(prior, post.theta)
    design = np.column_stack([np.ones(len(y)), counts])
    ols, *_ = np.linalg.lstsq(design, y, rcond=None)
    # the prior weighs as a few labels against 20,000: under 1e-4 of the slope
    assert coef[0] == pytest.approx(ols[1], rel=1e-4)
    grid = np.linspace(60.0, 200.0, 15)
    ours = intercept + coef[0] * grid
    theirs = ols[0] + ols[1] * grid
    assert np.degrees(np.max(np.abs(ours - theirs))) < 0.005


def test_with_few_labels_the_posterior_lies_between_prior_and_least_squares():
    # a user 30 % steeper than the population, seen in 5 noisy labels
    own = GENERIC.joints["index_mcp"]
    counts, y = _line(5, seed=2, slope=1.3 * own.coef[0], intercept=own.intercept, noise_deg=3.0)
    prior = _index_mcp_prior(counts.mean(axis=0))
    post = posterior(prior.design(counts), y, np.ones(len(y)), prior)
    _, coef = to_raw(prior, post.theta)
    ols = np.polyfit(counts[:, 0], y, 1)[0]
    lo, hi = sorted((own.coef[0], ols))
    assert lo < coef[0] < hi


def test_posterior_sd_shrinks_as_labels_add_up():
    sds = []
    for n in (0, 3, 30, 300, 3000):
        counts, y = _line(n, seed=3)
        prior = _index_mcp_prior(np.array([130.0]))
        post = posterior(prior.design(counts), y, np.ones(n), prior)
        sds.append(float(np.degrees(post.sd(prior.design(np.array([[130.0]])))[0])))
    assert all(a > b for a, b in zip(sds, sds[1:], strict=False)), sds
    assert sds[-1] < 0.1


def test_the_design_effect_is_one_for_independent_labels_and_the_cluster_size_for_copies():
    rng = np.random.default_rng(11)
    clusters = np.repeat(np.arange(400), 15)
    assert design_effect(rng.normal(0.0, 1.0, 6000), clusters) < 1.3
    copies = np.repeat(rng.normal(0.0, 1.0, 400), 15)  # every label of a block repeats one error
    assert design_effect(copies, clusters) == pytest.approx(15.0)
    # half shared, half own: rho = 0.5
    shared = copies + rng.normal(0.0, 1.0, 6000)
    assert design_effect(shared, clusters) == pytest.approx(1.0 + 14 * 0.5, rel=0.15)
    assert design_effect(copies, np.zeros(6000)) == 1.0  # one cluster: nothing to compare
    assert design_effect(copies[:400], np.arange(400)) == 1.0  # a label per cluster
    assert design_effect(np.array([0.1, np.nan, 0.2, 0.3]), np.array([0, 0, 1, 1])) == 1.0


def test_low_confidence_labels_errors_do_not_pass_for_shared_ones():
    # Independent label errors, but in a quarter of the blocks a third of the labels are 15°
    # off at weight 0.01 (the vision was unsure of them): taken at face value those blocks'
    # means move together, as if their errors were shared; standardised by their weights (an
    # error's sd is σ/√w) they are what they are, independent.
    own = GENERIC.joints["index_mcp"]
    rng = np.random.default_rng(15)
    blocks = np.repeat(np.arange(40), 15)
    unsure = (blocks % 4 == 0) & (np.tile(np.arange(15), 40) < 5)
    w = np.where(unsure, 0.01, 1.0)
    counts = rng.uniform(60.0, 200.0, (600, 1))
    errors = rng.normal(0.0, np.radians(1.0), 600) + np.where(unsure, np.radians(15.0), 0.0)
    y = own.intercept + own.coef[0] * counts[:, 0] + errors
    prior = _index_mcp_prior(counts.mean(axis=0))
    post = posterior(prior.design(counts), y, w, prior, robust=False, clusters=blocks)
    assert design_effect(errors, blocks) > 3.0
    assert post.design_effect < 1.5


def test_labels_whose_errors_repeat_in_blocks_move_the_map_as_far_as_the_blocks_warrant():
    # A video's 1 s blocks: 30 blocks of 15 frames, each block sweeping a stretch of the
    # sensor's range with one label bias shared by its frames. Counted as 450 independent
    # labels the posterior is sure of a slope the block biases bent; weighed by their design
    # effect it is as sure as 30 blocks allow, and stays nearer the population's slope.
    own = GENERIC.joints["index_mcp"]
    rng = np.random.default_rng(12)
    blocks = np.repeat(np.arange(30), 15)
    start = rng.uniform(60.0, 170.0, 30)
    counts = (start[blocks] + np.tile(np.linspace(0.0, 30.0, 15), 30))[:, None]
    bias = np.radians(4.0) * (counts[:, 0] - 130.0) / 70.0  # labels read steeper up the range
    bias += np.radians(2.0) * rng.normal(0.0, 1.0, 30)[blocks]
    y = own.intercept + own.coef[0] * counts[:, 0] + bias + rng.normal(0.0, np.radians(0.5), 450)
    prior = _index_mcp_prior(counts.mean(axis=0))
    design, w = prior.design(counts), np.ones(450)
    alone = posterior(design, y, w, prior, robust=False)
    blocked = posterior(design, y, w, prior, robust=False, clusters=blocks)
    assert alone.design_effect == 1.0
    assert blocked.design_effect > 5.0
    slope = [to_raw(prior, p.theta)[1][0] for p in (alone, blocked)]
    assert abs(slope[1] - own.coef[0]) < abs(slope[0] - own.coef[0])
    # its uncertainty grows with the design effect (the same noise level, fewer labels' worth)
    at = prior.design(np.array([[200.0]]))
    assert blocked.sd(at)[0] > 1.8 * alone.sd(at)[0]


def test_labels_repeated_within_their_blocks_weigh_as_one_label_each():
    # Each of 8 labels copied 60 times in its own block: the blocks' design effect is 60 and
    # the evidence is that of 8 labels (the likelihood tempered by 1/60), so the noise, the
    # prior's widening and the posterior are the 8 labels' own, exactly. (Counted as 480
    # labels, the evidence chose a noise 1.2x smaller: the noise prior's pseudo-label weighed
    # against 480 labels instead of 8.) The user is outside the population (offset 6°, slope
    # x1.6), so the widening is chosen, not merely kept at 1.
    own = GENERIC.joints["index_mcp"]
    counts, y = _line(8, seed=13, slope=1.6 * own.coef[0],
                      intercept=own.intercept + np.radians(6.0), noise_deg=2.0)  # fmt: skip
    prior = _index_mcp_prior(counts.mean(axis=0))
    once = posterior(prior.design(counts), y, np.ones(8), prior, robust=False)
    blocks = np.repeat(np.arange(8), 60)
    copies = posterior(prior.design(counts[blocks]), y[blocks], np.ones(480), prior,
                       robust=False, clusters=blocks)  # fmt: skip
    assert once.prior_scale > 1.0
    assert copies.design_effect == pytest.approx(60.0)
    assert copies.prior_scale == once.prior_scale
    assert copies.noise_rad == pytest.approx(once.noise_rad, rel=1e-12)
    assert copies.theta == pytest.approx(once.theta, rel=1e-9, abs=1e-12)
    assert copies.cov == pytest.approx(once.cov, rel=1e-9, abs=1e-15)
    # counted as 480 independent labels they would claim far more certainty
    alone = posterior(prior.design(counts[blocks]), y[blocks], np.ones(480), prior, robust=False)
    at = prior.design(np.array([[130.0]]))
    assert alone.sd(at)[0] < 0.5 * once.sd(at)[0]


def test_per_row_weights_are_honoured():
    counts, y = _line(400, seed=4)
    y = y.copy()
    y[:200] += np.radians(15.0)  # a biased half that vision marked as unsure
    w = np.ones(400)
    w[:200] = 1e-6
    prior = _index_mcp_prior(counts.mean(axis=0))
    post = posterior(prior.design(counts), y, w, prior, robust=False)
    clean = posterior(prior.design(counts[200:]), y[200:], w[200:], prior, robust=False)
    assert np.degrees(np.max(np.abs(post.theta - clean.theta))) < 0.01


def test_a_fraction_of_gross_labels_does_not_move_the_fit():
    counts, y = _line(300, seed=5)
    bad = y.copy()
    rng = np.random.default_rng(6)
    gross = rng.choice(300, 30, replace=False)  # 10 % off by 25..45°
    bad[gross] += np.radians(rng.uniform(25.0, 45.0, 30)) * rng.choice([-1.0, 1.0], 30)
    prior = _index_mcp_prior(counts.mean(axis=0))
    design = prior.design(counts)
    clean = posterior(np.delete(design, gross, 0), np.delete(y, gross), np.ones(270), prior)
    robust = posterior(design, bad, np.ones(300), prior)
    plain = posterior(design, bad, np.ones(300), prior, robust=False)
    grid = prior.design(np.linspace(60.0, 200.0, 15)[:, None])
    moved = np.degrees(np.max(np.abs(robust.predict(grid) - clean.predict(grid))))
    assert moved < 0.05  # Tukey gives the gross labels weight 0
    assert np.all(robust.robust[gross] == 0.0)
    assert np.degrees(np.max(np.abs(plain.predict(grid) - clean.predict(grid)))) > 1.0


def test_quadratic_coefficients_fold_back_to_raw_counts_exactly():
    rng = np.random.default_rng(7)
    centre = np.array([100.0, 80.0])
    prior = build_prior(("index_mcp", "index_pip"), "quadratic", centre,
                        GENERIC.joints["index_mcp"], sensor_scales(GENERIC.joints), 8)  # fmt: skip
    theta = rng.normal(0.0, 1.0, len(prior.mean)) * prior.sd
    intercept, coef = to_raw(prior, theta)
    counts = rng.uniform(40.0, 220.0, (50, 2))
    raw = intercept + expand_features("quadratic", counts) @ coef
    assert raw == pytest.approx(prior.design(counts) @ theta, abs=1e-9)


# --- through fit_profile ---------------------------------------------------------------------


def test_fit_profile_with_many_labels_matches_least_squares_on_the_paper_map():
    data, _ = synthetic_fit_data(2000, seed=8, curvature=0.0, coupling=0.0)
    result = fit_profile(data, choose="paper", robust=False)
    fit = result.fit_of("middle_pip")
    x = data.counts[:, data.sensors.index("middle_pip")]
    y = data.angles[:, JOINT_INDEX["middle_pip"]]
    slope, intercept = np.polyfit(x, y, 1)
    assert fit.coef[0] == pytest.approx(slope, rel=1e-3)
    assert fit.intercept + fit.coef[0] * 150.0 == pytest.approx(intercept + slope * 150.0, abs=1e-4)


def test_a_joint_with_one_label_is_shrunk_not_swung():
    data, truth = synthetic_fit_data(120, seed=9)
    angles = data.angles.copy()
    j = JOINT_INDEX["ring_pip"]
    angles[1:, j] = np.nan  # one label only
    angles[0, j] += np.radians(20.0)  # and it is a bad one
    result = fit_profile(dataclasses.replace(data, angles=angles))
    fit = result.fit_of("ring_pip")
    assert fit.n == 1 and fit.model == "linear"
    own = GENERIC.joints["ring_pip"]
    # the slope stays within the population's spread (1.5 sd of the gain) ...
    assert fit.coef[0] == pytest.approx(own.coef[0], rel=1.5 * GAIN_SD_LOG)
    assert np.isfinite(fit.sd_deg) and fit.sd_deg > 1.0
    Profile.from_dict(result.profile, "fit")


def test_a_joint_with_all_labels_nan_gets_the_prior_mean():
    data, _ = synthetic_fit_data(80, seed=10)
    angles = data.angles.copy()
    angles[:, JOINT_INDEX["thumb_ip"]] = np.nan
    result = fit_profile(dataclasses.replace(data, angles=angles))
    entry = result.profile["joints"]["thumb_ip"]
    own = GENERIC.joints["thumb_ip"]
    assert entry["fit"]["n"] == 0
    assert entry["intercept"] == pytest.approx(own.intercept, abs=1e-12)
    assert entry["coef"] == pytest.approx(own.coef, abs=1e-15)
    labelled = result.profile["joints"]["index_mcp"]["fit"]["sd_deg"]
    assert entry["fit"]["sd_deg"] > 10 * labelled


def test_uncertainty_is_in_the_report_and_the_profile_and_round_trips(tmp_path):
    data, _ = synthetic_fit_data(60, seed=11)
    result = fit_profile(data)
    text = format_report(result)
    assert "sd°" in text.splitlines()[2] and "noise°" in text.splitlines()[2]
    path = tmp_path / "p.json"
    save_profile(Profile.from_dict(result.profile, "fit"), path)
    loaded = Profile.load(path)
    fit = loaded.joints["index_mcp"].fit
    assert fit is not None and fit["sd_deg"] == pytest.approx(result.fit_of("index_mcp").sd_deg)
    assert 0.0 < fit["noise_deg"] < 3.0  # synthetic label noise is 0.5°
    assert Profile.from_json(loaded.to_json(), "again") == loaded


def test_old_profiles_without_the_new_fields_still_load():
    text = GENERIC.to_json()
    assert "faulty_sensors" not in text and "sd_deg" not in text
    assert Profile.from_json(text, "old").faulty_sensors == {}
    bad = json.loads(text)
    bad["faulty_sensors"] = {"elbow": "broken"}
    with pytest.raises(CalibrationError, match="faulty_sensors.elbow: unknown key"):
        Profile.from_dict(bad, "p.json")
    bad["faulty_sensors"] = {"index_mcp": 3}
    with pytest.raises(CalibrationError, match="faulty_sensors.index_mcp"):
        Profile.from_dict(bad, "p.json")
    bad["faulty_sensors"] = {}
    bad["joints"]["index_mcp"]["fit"]["sd_deg"] = "wide"
    with pytest.raises(CalibrationError, match=r"joints.index_mcp.fit.sd_deg"):
        Profile.from_dict(bad, "p.json")


# --- faulty sensors ----------------------------------------------------------------------------


def test_a_stuck_sensor_is_detected_and_its_joint_is_implied_not_fitted_on_a_constant():
    data, truth = synthetic_fit_data(150, seed=12, dead={"middle_mcp": 120})
    result = fit_profile(data)
    assert "did not move" in dict(result.dead_sensors)["middle_mcp"]
    fit = result.fit_of("middle_mcp")
    assert fit.model == "implied" and "middle_mcp" not in fit.sensors
    assert "ring_mcp" in fit.sensors  # the finger it follows
    entry = result.profile["joints"]["middle_mcp"]
    assert entry["model"] == "ridge" and entry["fit"]["fitter_model"] == "implied"
    assert result.profile["faulty_sensors"] == {
        "middle_mcp": dict(result.dead_sensors)["middle_mcp"]
    }
    # no joint reads the stuck sensor
    assert all("middle_mcp" not in e["sensors"] for e in result.profile["joints"].values())
    text = format_report(result)
    assert (
        "middle_mcp: did not move" in text and "middle_mcp: paper sensor middle_mcp faulty" in text
    )
    # these synthetic fingers move independently, so the rest of the hand implies little: the
    # implied map must then be no worse than the joint's mean, never a swing on a constant
    profile = Profile.from_dict(result.profile, "fit")
    mapped = Mapper.from_profile(profile, data.sensors).map_batch(data.counts)
    true = truth.angles[:, JOINT_INDEX["middle_mcp"]]
    err = mapped[:, JOINT_INDEX["middle_mcp"]] - true
    assert np.sqrt(np.mean(err**2)) <= 1.02 * np.std(true)


def test_a_stuck_dip_sensor_falls_back_to_the_fitted_ratio():
    ratios = {"index": 0.58, "middle": 0.74, "ring": 0.66, "pinky": 0.6}
    data, _ = synthetic_fit_data(200, seed=13, dip_ratio=ratios, dead={"ring_dip": 90})
    result = fit_profile(data)
    assert result.chosen["ring_dip"] == "ratio"
    assert result.profile["joints"]["ring_dip"]["model"] == "ratio"
    assert result.dip_ratio["ring"] == pytest.approx(0.66, abs=0.02)
    assert "sensor ring_dip faulty" in result.notes["ring_dip"]
    assert result.chosen["index_dip"] != "ratio"  # the live DIP sensors keep their maps


def test_a_noisy_sensor_that_does_not_follow_its_joint_is_faulty():
    data, _ = synthetic_fit_data(150, seed=14)
    counts = data.counts.copy()
    rng = np.random.default_rng(15)
    col = data.sensors.index("pinky_pip")
    counts[:, col] = np.round(110.0 + rng.normal(0.0, 6.0, data.n))  # moves, but not with PIP
    faults = dict(find_sensor_faults(counts, data.angles, data.sensors, 255))
    assert set(faults) == {"pinky_pip"} and "does not follow pinky_pip" in faults["pinky_pip"]
    result = fit_profile(dataclasses.replace(data, counts=counts))
    assert result.chosen["pinky_pip"] == "implied"


def test_healthy_sensors_are_not_called_faulty():
    for seed in (16, 17, 18):
        data, _ = synthetic_fit_data(60, seed=seed, curvature=0.4, coupling=1.0, outliers=3)
        assert find_sensor_faults(data.counts, data.angles, data.sensors, 255) == []


def test_every_sensor_constant_is_refused_with_the_reason():
    data, _ = synthetic_fit_data(40, seed=19)
    flat = FitData(data.sensors, np.full_like(data.counts, 100.0), data.angles)
    with pytest.raises(CalibrationError, match="no joint could be fitted: .* faulty"):
        fit_profile(flat)


def test_a_session_without_any_label_is_refused():
    data, _ = synthetic_fit_data(10, seed=20)
    with pytest.raises(CalibrationError, match="carry no label"):
        fit_profile(dataclasses.replace(data, angles=np.full_like(data.angles, np.nan)))


# --- status --------------------------------------------------------------------------------------


def test_status_names_the_active_profiles_faulty_sensors(tmp_path):
    data, _ = synthetic_fit_data(120, seed=21, dead={"index_pip": 200})
    profile = Profile.from_dict({**fit_profile(data).profile, "id": "bob-1"}, "fit")
    save_profile(profile, tmp_path / "bob.json")

    async def scenario() -> dict:
        async with running(tmp_path, "") as (daemon, _):
            reply = await daemon.reload(reason="test", name="bob")
            assert reply["ok"], reply
            return daemon.status()

    status = asyncio.run(scenario())
    faulty = status["calibration"]["faulty_sensors"]
    assert set(faulty) == {"index_pip"} and "did not move" in faulty["index_pip"]
    from handeyed.commands.status import summary

    assert "faulty    sensor index_pip: did not move" in summary(status, "handeyed")
    assert set(SENSORS_22) >= set(faulty)


def _coupled_fit_with_a_flexion_linked_label_error(joint: str, knuckle: str) -> tuple[float, float]:
    """``joint`` labelled only with ``knuckle`` (an MCP) at 20..60°, by labels whose error
    grows 0.25 rad per rad of that flexion: the ``coupled`` map's slope on the knuckle's
    sensor (rad/rad) and its RMS error over every pose (degrees)."""
    data, truth = synthetic_fit_data(400, seed=1, coupling=0.2)
    j, mcp = JOINT_INDEX[joint], truth.angles[:, JOINT_INDEX[knuckle]]
    band = np.flatnonzero((mcp > np.radians(20.0)) & (mcp < np.radians(60.0)))[:40]
    angles = np.array(data.angles)
    angles[:, j] = np.nan
    error = 0.25 * (mcp[band] - mcp[band].mean())
    noise = np.random.default_rng(2).normal(0.0, np.radians(2.0), len(band))
    angles[band, j] = truth.angles[band, j] + error + noise
    fit = fit_profile(dataclasses.replace(data, angles=angles)).per_model["coupled"][joint]
    slope = fit.coef[fit.sensors.index(knuckle)] / sensor_scales(GENERIC.joints)[knuckle]
    x = data.counts[:, [data.sensors.index(s) for s in fit.sensors]]
    err_deg = np.degrees(np.sqrt(np.mean((fit.intercept + x @ fit.coef - truth.angles[:, j]) ** 2)))
    return slope, float(err_deg)


def test_a_thumb_map_does_not_take_the_index_knuckle_for_a_coupling():
    # The thumb-index web sensor feels index MCP flexion by -8..8 counts/rad over its 140
    # (THUMB_CROSS_SD, RMS 0.033 rad/rad). TM abduction labelled with an error that follows the
    # index MCP (the back view's spreads move the index knuckle with the thumb) must not make
    # the coupled map read the index MCP sensor at that slope and swing once the index finger
    # curls (subject 21's session: 6.9° held-out with CROSS_SD's 0.25 there, 1.75° with the
    # documented sd).
    slope, err_deg = _coupled_fit_with_a_flexion_linked_label_error("thumb_tm_abd", "index_mcp")
    # with the 0.25 sd of an undocumented coupling: 0.18 rad/rad, 8.7° over every pose
    assert slope < 0.15
    assert err_deg < 7.0


def test_an_abduction_map_does_not_take_a_flexion_linked_label_error_for_a_coupling():
    # A spread sensor's pull by the MCPs is documented up to 0.093 rad/rad (ABDUCTION_MCP_SD):
    # ring abduction labelled only with the ring MCP at 20..60°, by labels whose error grows
    # 0.25 rad per rad of MCP flexion (vision's spread labels err with the flexion), must not
    # make the coupled map read the ring MCP sensor at the labels' 0.25 and extrapolate it.
    slope, err_deg = _coupled_fit_with_a_flexion_linked_label_error("ring_abd", "ring_mcp")
    # with the 0.25 sd every sensor pair shares: 0.14 rad/rad, 6.7° over every pose
    assert slope < 0.125
    assert err_deg < 6.0
