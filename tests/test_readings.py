"""The paper's alternative readings: Eq. 77 as printed (``aero.moment_divisor``), the
reproduce variants of the PD readings, the filtered ``w_d``, the ESDU scale lengths, and the
per-reading verdicts.

Each option changes what it should and nothing else; the default stays bit-identical
(compared within one process, option omitted against option at its default, so nothing needs
to be stored); the verdict logic per reading is checked on synthetic rows.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from kern import Models

from quadwind.runs import reproduce as rp
from quadwind.runs.reproduce import claims as cl
from quadwind.runs.reproduce.plan import PD_READINGS, ROTOR_CAP, SPREAD_VARIANTS, VARIANTS
from quadwind.sim import load, simulate
from quadwind.state import IW

SHORT = ["simulation.duration=0.3"]  # 300 RK4 steps


def _flight(scenario, *sets):
    return simulate(load(scenario, [*SHORT, *sets]))


# -- aero.moment_divisor (Eq. 77 as printed) -------------------------------------------------


@pytest.mark.parametrize(
    "explicit",
    [
        "aero.moment_divisor=inertia",
        "controller.w_d_filter=0.0",
        "turbulence.scale_lengths=paper",
    ],
)
def test_new_options_at_their_default_are_bit_identical(explicit):
    a = _flight("paper-s1")
    b = _flight("paper-s1", explicit)
    assert a.status == b.status
    np.testing.assert_array_equal(a.data, b.data)


def _rhs_at(cfg, W_body):
    """``x'`` at rest and level, rotors stopped, with relative wind ``W_body`` (no turbulence)."""
    m = Models(cfg)
    x = np.zeros(13)
    x[2] = 5.0
    x[6] = 1.0  # q = identity
    # still air and a body at rest: the relative wind is the held turbulence (Eq. 38)
    m.mean_wind = lambda t, z: np.zeros(3)
    return m.rhs(x, 0.0, np.zeros(4), W_body), m.args


def test_moment_divisor_mass_turns_the_body_at_m_a_over_m():
    W = np.array([7.0, -3.0, 2.0])
    base = ["wind.enabled=false", "controller.kind=none"]
    d_J, args = _rhs_at(load("paper-s1", base), W)
    d_m, _ = _rhs_at(load("paper-s1", [*base, "aero.moment_divisor=mass"]), W)
    rho, C_M = args.aero.rho, args.aero.C_M
    m_a = 0.5 * rho * C_M * np.linalg.norm(W) * W  # Eq. (15)
    np.testing.assert_allclose(d_J[IW : IW + 3], m_a * np.asarray(args.veh.Jinv), rtol=1e-14)
    np.testing.assert_allclose(d_m[IW : IW + 3], m_a / args.veh.m, rtol=1e-14)
    # everything but w' is the same: the force, the kinematics
    rest = np.r_[0:IW]
    np.testing.assert_array_equal(d_J[rest], d_m[rest])
    # on this vehicle 1/m against 1/J: 5.3-18.4 times smaller (m / J_i)
    ratio = d_J[IW : IW + 3] / d_m[IW : IW + 3]
    np.testing.assert_allclose(ratio, args.veh.m * np.asarray(args.veh.Jinv), rtol=1e-12)


def test_moment_divisor_mass_changes_the_logged_T_and_nothing_at_step_zero_but_w():
    a = _flight("paper-s1")
    b = _flight("paper-s1", "aero.moment_divisor=mass")
    m = load("paper-s1").vehicle.mass
    # the logged T is what the plant feels: m_a / m under the hypothesis
    np.testing.assert_allclose(b.T, b.aero_moment / m, rtol=1e-12, atol=1e-15)
    assert np.abs(a.T).max() > 10 * np.abs(b.T).max()
    # same start, same force law: the first row is the same, then the attitude parts
    np.testing.assert_array_equal(
        a.data[0, : b.columns.index("p")], b.data[0, : b.columns.index("p")]
    )
    assert not np.array_equal(a.rates, b.rates)


def test_moment_divisor_is_validated():
    from quadwind.config import ConfigError

    with pytest.raises(ConfigError):
        load("paper-s1", ["aero.moment_divisor=area"])


# the ESDU lengths are an argument type of their own: this is the only flight that compiles
# it (half a minute); tests/test_scale_lengths.py checks the lengths in the default run
@pytest.mark.slow
def test_esdu_changes_the_turbulence_only():
    a = _flight("paper-s1")
    b = _flight("paper-s1", "turbulence.scale_lengths=esdu", "turbulence.roughness=0.03")
    # the filters start from the same normalised stationary state, and the intensities do not
    # depend on the lengths: the first row is the same, then only the turbulence process moves
    # (and, through it, the flight; tests/test_scale_lengths.py checks it in open loop)
    np.testing.assert_array_equal(a.data[0], b.data[0])
    assert not np.array_equal(a["turb_u"][1:50], b["turb_u"][1:50])
    np.testing.assert_array_equal(a["sigma_u"][:50], b["sigma_u"][:50])
    # without turbulence the reading of its scale lengths changes nothing
    c = _flight("paper-s1", "turbulence.enabled=false")
    d = _flight("paper-s1", "turbulence.enabled=false", "turbulence.scale_lengths=esdu")
    np.testing.assert_array_equal(c.data, d.data)


def test_w_d_filter_acts_only_with_the_numerical_w_d():
    a = _flight("paper-s1")
    b = _flight("paper-s1", "controller.w_d_filter=0.02")
    np.testing.assert_array_equal(a.data, b.data)
    c = _flight("paper-s1", "controller.w_d=numerical")
    d = _flight("paper-s1", "controller.w_d=numerical", "controller.w_d_filter=0.02")
    assert not np.array_equal(c.rotor_commands, d.rotor_commands)


def test_rotor_cap_clips_pd_and_leaves_the_rsmc_below_it_alone():
    # the printed PD spikes to thousands of rad/s before it diverges at 0.72 s
    one = "simulation.duration=1.0"
    a = _flight("paper-s1", "controller.kind=pd", one)
    b = _flight("paper-s1", "controller.kind=pd", one, f"vehicle.max_rotor_speed={ROTOR_CAP}")
    assert a.rotor_commands.max() > 5 * ROTOR_CAP
    assert b.rotor_commands.max() <= ROTOR_CAP and b.rotor_speeds.max() <= ROTOR_CAP
    c = _flight("paper-s1")
    d = _flight("paper-s1", f"vehicle.max_rotor_speed={ROTOR_CAP}")
    assert c.rotor_commands.max() < ROTOR_CAP
    np.testing.assert_array_equal(c.data, d.data)


# -- the plan --------------------------------------------------------------------------------


def test_new_variants_set_what_they_name():
    assert VARIANTS["wd-filtered"][0] == {
        "controller.w_d": "numerical",
        "controller.w_d_filter": 0.02,
    }
    for tau in ("0.005", "0.05"):
        assert VARIANTS[f"wd-filtered-{tau}"][0]["controller.w_d_filter"] == float(tau)
    assert VARIANTS["esdu"][0] == {"turbulence.scale_lengths": "esdu", "turbulence.roughness": 0.03}
    assert VARIANTS["eq77-printed"][0] == {"aero.moment_divisor": "mass"}
    assert (
        "hypothesis" in VARIANTS["eq77-printed"][1] and "not physics" in VARIANTS["eq77-printed"][1]
    )
    for v in PD_READINGS:
        capped = VARIANTS[f"{v}+cap"][0]
        assert capped == {**VARIANTS[v][0], "vehicle.max_rotor_speed": ROTOR_CAP}
        assert v == "paper" or v in SPREAD_VARIANTS
        assert f"{v}+cap" in SPREAD_VARIANTS
    for v in ("aero-0.1", "aero-0.05"):
        assert "C_D S" in VARIANTS[v][1]


def test_every_variant_loads_and_its_command_repeats_it():
    for v in VARIANTS:
        for c in ("rsmc", "pd"):
            spec = rp.RunSpec("paper-s2", c, v, 1)
            cfg = spec.config()
            for k, val in VARIANTS[v][0].items():
                sec, key = k.split(".")
                assert getattr(getattr(cfg, sec), key) == val, (v, k)
            assert spec.command().startswith("quadwind run paper-s2 --set controller.kind=")


def test_full_plan_keeps_its_size():
    full, quick = rp.plan(1), rp.plan(1, quick=True)
    assert len(full) <= 600  # a few minutes on 2 cores: PD diverges early in most of them
    assert len(quick) <= 60
    assert {s.variant for s in quick} >= {"projected+filtered", "projected+filtered+cap"}


# -- verdicts per reading (synthetic rows) ---------------------------------------------------


def _row(sc, ctrl, variant, seed, **kw):
    r = dict(
        run_id=f"{sc}__{ctrl}__{variant}__s{seed}",
        scenario=sc,
        controller=ctrl,
        variant=variant,
        seed=seed,
        study="main" if seed == 1 else "seeds",
        status="ok",
        diverged_at=math.nan,
        delta_p=0.2,
        delta_a=0.5,
        t_enter=9.0,
        t_converge=9.5,
        rms_pos_after20=0.3,
        peak_rotor=550.0,
        peak_rotor_after20=280.0,
        rms_rate_after20=0.18,
        command=f"quadwind run {sc} --set controller.kind={ctrl}",
        **{f"max_{q}_{i}": 0.1 for q in "DT" for i in "xyz"},
    )
    r.update(kw)
    return r


def _reading(variant, seeds, pd=None, rsmc=None):
    """Rows of one reading: ``pd(seed) -> dict`` / ``rsmc(seed) -> dict`` override the runs."""
    rows = []
    for s in seeds:
        for sc in rp.SCENARIOS:
            rows.append(_row(sc, "rsmc", variant, s, **(rsmc(s) if rsmc else {})))
            base = dict(rms_pos_after20=0.9, peak_rotor=1100.0, rms_rate_after20=0.3)
            rows.append(_row(sc, "pd", variant, s, **{**base, **(pd(s) if pd else {})}))
    return rows


def _claims(rows):
    return {c.key: c for c in rp.evaluate_claims(rows, seed=1)}


DIVERGED = dict(status="diverged", diverged_at=0.7)


def test_per_reading_verdicts_follow_each_readings_seed_spread():
    seeds = range(1, 6)
    rows = _reading("paper", seeds, pd=lambda s: DIVERGED)
    rows += _reading("thrust-projected", seeds)  # the paper's picture: RSMC better
    # PD tracks better than the RSMC in 2 of 5 seeds
    rows += _reading(
        "projected+numerical", seeds, pd=lambda s: {"rms_pos_after20": 0.1} if s <= 2 else {}
    )
    # PD hits the cap in every run: the ratio is the cap's
    rows += _reading("projected+numerical+cap", seeds, pd=lambda s: {"peak_rotor": ROTOR_CAP})
    # the RSMC diverges under this reading (the raw second difference)
    rows += _reading("wd-numerical", seeds, rsmc=lambda s: DIVERGED if s == 3 else {})
    c = _claims(rows)
    track = c["rsmc-tracks-better"].per_reading
    assert track["paper"][0] == "no contest: PD diverges"
    assert track["thrust-projected"][0] == "holds"
    assert track["projected+numerical"][0] == "holds in 3 of 5 seeds"
    assert (
        track["wd-numerical"][0]
        == "holds in 4 of 5 seeds; marginal (RSMC diverges in 2 of 10 runs)"
    )
    assert track["projected+numerical+cap"][0] == "holds"
    twice = c["pd-twice"].per_reading
    assert twice["thrust-projected"][0] == "holds"
    assert twice["projected+numerical+cap"][0] == f"n/a: PD's peak is the {ROTOR_CAP:g} rad/s cap"
    # the headline verdict keeps the printed PD's "no contest" and names every reading's
    v = c["rsmc-tracks-better"].verdict
    assert v.startswith("no contest: PD diverges (paper-s1 at 0.7 s, paper-s2 at 0.7 s); ")
    assert "holds: `thrust-projected`, `projected+numerical+cap`" in v
    assert "holds in some seeds: `projected+numerical`" in v and "marginal: `wd-numerical`" in v
    assert "no contest: `paper`" in v
    # PD_READINGS' order, each +cap after its reading
    assert list(track) == [
        "paper",
        "wd-numerical",
        "thrust-projected",
        "projected+numerical",
        "projected+numerical+cap",
    ]


def test_a_reading_where_pd_diverges_in_some_runs_is_judged_on_the_rest():
    seeds = range(1, 5)
    rows = _reading("paper", seeds, pd=lambda s: DIVERGED)
    # PD diverges in paper-s1 only: there the RSMC wins by default, in paper-s2 it is compared
    rows += [
        r if not (r["controller"] == "pd" and r["scenario"] == "paper-s1") else {**r, **DIVERGED}
        for r in _reading("thrust-projected", seeds)
    ]
    c = _claims(rows)
    assert c["rsmc-tracks-better"].per_reading["thrust-projected"][0] == (
        "holds (PD diverges in 4 of 8 runs)"
    )
    # pd-twice needs PD flown in both scenarios
    assert c["pd-twice"].per_reading["thrust-projected"][0].startswith("does not hold")


def test_only_the_paper_reading_gives_the_old_verdict():
    rows = _reading("paper", [1, 2], pd=lambda s: DIVERGED)
    c = _claims(rows)
    assert c["pd-twice"].verdict == "no contest: PD diverges (paper-s1 at 0.7 s, paper-s2 at 0.7 s)"
    assert list(c["pd-twice"].per_reading) == ["paper"]


def test_drag_meaning_numbers():
    text = cl.drag_meaning(1.225, 1.35, 0.135, 135.0, (7.35, 18.15, 25.5), 0.2, 0.5, 15.1, 10.5)
    for s in (
        "C_D S = 1.35 m^2: 83 N at 10 m/s",
        "0.61 m/s^2 on the 135-kg vehicle",
        "below 5.7 m/s",
        "C_D S = 0.135 and 0.0675 m^2",
        "not physical",
        "only below 6.7 m/s",
        "below 28.6 m/s",
    ):
        assert s in text, s


def test_pd_readings_are_also_judged_against_the_rsmcs_paper_runs():
    seeds = range(1, 4)
    rows = _reading("paper", seeds, pd=lambda s: DIVERGED)
    # under this reading the RSMC diverges, and PD tracks better than the RSMC's paper runs
    rows += _reading(
        "projected+numerical",
        seeds,
        pd=lambda s: {"rms_pos_after20": 0.1},
        rsmc=lambda s: DIVERGED,
    )
    c = _claims(rows)["rsmc-tracks-better"]
    assert c.per_reading["projected+numerical"][0] == (
        "does not hold (RSMC diverges in 6 of 6 runs)"
    )
    assert c.vs_paper["projected+numerical"][0] == "does not hold"
    assert "RSMC 0.3 vs PD 0.1" in c.vs_paper["projected+numerical"][1]
    # the oscillation claim keeps its own metric: PD's 0.3 rad/s against the RSMC's 0.18
    o = _claims(rows)["rsmc-oscillates-less"]
    assert o.vs_paper["projected+numerical"][0] == "holds"
    assert "pd-twice" not in {k for k, cc in _claims(rows).items() if cc.vs_paper}
