"""The coupling step of `glovedrv setup`'s calibration: each long finger's MP vs PIP from the capture's fist."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from test_setup_calibrate_hand import run_synthetic_setup

from glovedrv.errors import ProfileError
from glovedrv.features.frontend import FrontEnd
from glovedrv.profile.io import load_hand_profile, save_profile
from glovedrv.profile.models import HandProfile
from glovedrv.setup.calibrate_coupling import LONG, CouplingFit, apply_coupling, fit_coupling
from glovedrv.setup.calibrate_hand import FIST_HOLD_S, OPEN_HOLDS_S, calibration_frames
from glovedrv.synergy import dip_ratios, mp_from_pip_fingers

TRUE_MP = {"index": 0.62, "middle": 0.85, "ring": 0.72, "little": 0.55}
TRUE_DIP = {"index": 0.5, "middle": 0.9, "ring": 0.75, "little": 0.45}


def _with(prof: HandProfile, **update) -> HandProfile:
    d = prof.model_dump(mode="python")
    d.update(update)
    return HandProfile.model_validate(d)


@pytest.fixture(scope="module")
def prof(hand):
    return hand  # the built-in right hand (conftest)


@pytest.fixture(scope="module")
def cam(camera):
    return camera


@pytest.fixture(scope="module")
def holds(prof, cam):
    """Features of the open-hand and fist holds of the calibration motion performed by a hand with its own
    couplings, read with a profile that has none."""
    user = _with(prof, coupling={f: {"dip_from_pip": TRUE_DIP[f], "mp_from_pip": TRUE_MP[f]} for f in LONG})
    fe = FrontEnd(prof, cam)
    op, fi = [], []
    for fr in calibration_frames(user, cam, fps=10, seed=3, spans_s=OPEN_HOLDS_S + FIST_HOLD_S):
        t = fr.timestamp_ns / 1e9
        (fi if any(a <= t <= b for a, b in FIST_HOLD_S) else op).append(fe.extract(fr))
    return op, fi


def test_the_fist_recovers_each_fingers_mp_coupling(prof, cam, holds):
    op, fi = holds
    fit = fit_coupling(op, fi, prof, cam)
    assert all(n >= 5 for n in fit.frames), fit
    got = dict(zip(LONG, fit.mp_from_pip, strict=True))
    for f in LONG:
        assert got[f] == pytest.approx(TRUE_MP[f], abs=0.04), (f, got)
    out, changes, warnings = apply_coupling(prof, fit)
    assert not warnings and len(changes) == 4
    for f in LONG:
        c = getattr(out.coupling, f)
        assert c.mp_from_pip == pytest.approx(got[f], abs=1e-3) and c.dip_from_pip is None
    # the estimator's priors follow: MP from PIP per finger, DIP still the shared ratio
    mp = mp_from_pip_fingers(out, np.full(4, 100.0))
    assert np.allclose(mp, [TRUE_MP[f] * 100 for f in LONG], atol=6.0)
    assert np.allclose(dip_ratios(out), prof.synergies.dip_per_pip)


def test_an_open_hand_instead_of_a_fist_is_not_fitted(prof, cam, holds):
    op, _ = holds
    fit = fit_coupling(op, op, prof, cam)
    out, changes, warnings = apply_coupling(prof, fit)
    assert not changes and len(warnings) == 4 and all("tight fist" in w for w in warnings)
    assert out.coupling == prof.coupling


def test_too_few_fist_frames_keep_the_coupling_and_a_typed_in_dip_ratio_is_kept(prof, cam, holds):
    op, fi = holds
    typed = _with(prof, coupling={"ring": {"dip_from_pip": 0.8, "mp_from_pip": 1.3}})
    out, changes, warnings = apply_coupling(typed, fit_coupling(op, fi[:3], typed, cam))
    assert not changes and all("need 5" in w for w in warnings)
    assert out.coupling.ring.mp_from_pip == 1.3
    fit = CouplingFit((60.0, 70.0, 80.0, 50.0), (2.0,) * 4, (0.0,) * 4, (9,) * 4, (False,) * 4)
    out, changes, _ = apply_coupling(typed, fit)
    assert out.coupling.ring.dip_from_pip == 0.8 and out.coupling.ring.mp_from_pip == 0.8
    assert "setup" in out.coupling.source


def test_a_fitted_profile_round_trips_and_bad_values_are_refused(prof, tmp_path):
    fit = CouplingFit((60.0, 70.0, 90.0, 50.0), (2.0,) * 4, (0.0,) * 4, (9,) * 4, (False, False, True, False))
    out, changes, _ = apply_coupling(prof, fit)
    assert any(c.startswith("ring MP/PIP >= 0.90") for c in changes)
    p = tmp_path / "fitted.yaml"
    save_profile(out, p)
    back = load_hand_profile(p)
    assert back.coupling == out.coupling and back.coupling.middle.mp_from_pip == 0.7
    assert back.coupling.middle.dip_from_pip is None
    for bad, key in ((".nan", "coupling.index.mp_from_pip"), ("2.5", "coupling.index.mp_from_pip"),
                     ("-0.1", "coupling.index.mp_from_pip")):
        text = p.read_text().replace("mp_from_pip: 0.6", f"mp_from_pip: {bad}", 1)
        assert text != p.read_text()
        q = tmp_path / "bad.yaml"
        q.write_text(text)
        with pytest.raises(ProfileError) as ei:
            load_hand_profile(q)
        msg = str(ei.value)
        assert key in msg and str(q) in msg and "\n" not in msg, msg


def test_bad_coupling_exits_2_with_one_line(prof, tmp_path, capsys):
    from glovedrv.cli.main import main

    d = prof.model_dump(mode="python")
    d["coupling"] = {"little": {"mp_from_pip": float("inf")}}
    p = tmp_path / "inf.yaml"
    p.write_text(yaml.safe_dump(d))
    rc = main(["profile", "show", str(p)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "coupling.little.mp_from_pip" in err and str(p) in err, err


@pytest.mark.slow
def test_setup_on_a_synthetic_hand_with_its_own_coupling_stores_it(prof, tmp_path, monkeypatch, capsys):
    """`glovedrv setup NAME --source synthetic --synthetic-hand H --measure-hand --yes` on a hand whose YAML
    carries its own coupling: the saved profile has each long finger's MP / PIP near the hand's. The posture
    prior's build is stubbed out (as in the curl-range test): it does not take part in the fit."""
    user = _with(prof, name="carl",
                 coupling={f: {"dip_from_pip": TRUE_DIP[f], "mp_from_pip": TRUE_MP[f]} for f in LONG})
    rc, out = run_synthetic_setup(monkeypatch, tmp_path, capsys, "carl", user, fps=6)
    assert rc == 0, out
    assert "coupling: index MP/PIP" in out, out
    got = load_hand_profile("carl").coupling
    for f in LONG:
        c = getattr(got, f)
        assert c is not None and c.dip_from_pip is None, (f, got)
        assert c.mp_from_pip == pytest.approx(TRUE_MP[f], abs=0.06), (f, got)
