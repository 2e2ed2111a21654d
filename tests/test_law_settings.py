"""The laws' numbers: one settings object read from data/law.toml, each value with its reason, and
the pieces of the improved law (its state's save/restore, its step control, its model guards)."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest

from plant.parameters import ParameterError, data_dir
from rpc.iteration import LawSettings
from rpc.iteration._lawsettings import load_law_settings


def test_every_number_has_a_reason_and_the_file_is_the_one_place():
    s = LawSettings.shipped()
    names = [f.name for f in fields(LawSettings) if f.name != "reasons"]
    assert len(names) >= 25
    for n in names:
        assert len(s.reason(n)) > 30, n              # a reason, not a label
    # the file holds exactly these (tomllib reads it independently of the loader)
    import tomllib

    raw = tomllib.loads((data_dir() / "law.toml").read_text())
    assert sorted(raw) == sorted(names)
    assert all(raw[n]["value"] == getattr(s, n) for n in names)


def test_a_bad_settings_file_is_refused_by_name(tmp_path):
    text = (data_dir() / "law.toml").read_text()
    p = tmp_path / "law.toml"
    p.write_text(text + '\n[new_knob]\nvalue = 1\nreason = "none"\n')
    with pytest.raises(ParameterError, match="unknown setting.*new_knob"):
        load_law_settings(p)
    p.write_text(text.replace("[backoff]", "[backoffx]"))
    with pytest.raises(ParameterError, match="missing setting.*backoff"):
        load_law_settings(p)
    p.write_text(text.replace('value = 0.5\nreason = "the step is halved', 'value = -0.5\nreason = "the step is halved'))
    with pytest.raises(ParameterError, match="backoff"):
        load_law_settings(p)
    with pytest.raises(ParameterError, match="whole number"):
        LawSettings.shipped().with_values(limit_retreats=2.5)


def test_the_state_is_saved_and_restored_from_its_fields():
    from rpc.iteration._lines import LineMatrix
    from rpc.iteration.laws import ImprovedState

    H = LineMatrix(np.ones((2, 4, 3), complex), 5, 20)
    st = ImprovedState(n_record=38, H0=H, H=H, Hinv=H, beta_line=np.linspace(0, 1, 20), step=0.25,
                       best_err=3.5, best_iter=2, specimen_retired=True)
    rec = st.to_record()
    assert set(rec) == {f.name for f in fields(ImprovedState)}
    back = ImprovedState.from_record(rec)
    assert back.step == 0.25 and back.best_iter == 2 and back.specimen_retired
    np.testing.assert_array_equal(back.beta_ident, st.beta_line)   # the identification's gain kept
    assert back.min_err == 3.5                                      # the least error: the best's
    # a run file written before a field existed: its default (inf is saved as None)
    old = {k: v for k, v in rec.items() if k not in ("min_err", "servo_used")}
    old["best_err"] = None
    again = ImprovedState.from_record(old)
    assert again.servo_used and math.isinf(again.best_err) and math.isinf(again.min_err)


def test_step_control_grows_backs_off_and_retreats_within_its_bounds():
    from rpc.iteration.laws import Acceptance, ImprovedState, StepControl
    from rpc.iteration._lines import LineMatrix
    from rpc.iteration.models import RecordGrid

    s = LawSettings.shipped()
    n = 64
    f = np.fft.rfftfreq(n, 1 / 64.0)
    grid = RecordGrid(n, 64.0, (f >= 2) & (f <= 10))
    H = LineMatrix(np.ones((1, 1, 9), complex), 2, f.size)
    st = ImprovedState(n_record=n, H0=H, H=H, Hinv=H, beta_line=np.ones(f.size), step=s.improved_step_max)
    c = StepControl(st, grid, s)
    assert c.retreat() is None                      # no step made yet: nothing to shorten
    c.rejected()
    assert st.step == s.backoff * s.improved_step_max
    c.accepted(had_base=True)
    c.accepted(had_base=True)
    assert st.step == s.improved_step_max           # grows back, never past the cap
    st.U_best = np.zeros((1, f.size), complex)
    st.E_best = np.ones((1, f.size), complex)
    U_next = c.next_drive(np.ones((1, f.size), complex))
    assert np.allclose(U_next[:, grid.band_lines], s.improved_step_max) and not np.any(U_next[:, ~grid.band_lines])
    shorter = c.retreat()
    assert np.allclose(shorter[:, grid.band_lines], s.backoff * s.improved_step_max)
    a = Acceptance(s)
    assert a.accepts(1.0 + s.drift_margin, 1.0) and not a.accepts(1.0 + 2 * s.drift_margin, 1.0)


def test_model_guards_are_named_ordered_and_stop_at_the_first_that_fails():
    from types import SimpleNamespace

    from rpc.iteration.laws import STEP_GUARDS
    from rpc.iteration.laws._choice import choose

    assert [g.name for g in STEP_GUARDS] == ["plates", "not retired", "fits", "trust", "starts", "step"]
    assert all(len(g.reason) > 20 for g in STEP_GUARDS)
    calls = []

    class Trial(SimpleNamespace):
        def fits(self):
            calls.append("fit")
            self.residual_pct = 1.0
            return True

        def starts(self):
            calls.append("start")
            return True

        def steps(self):
            calls.append("step")
            return True

    law = SimpleNamespace(physical=object(), st=SimpleNamespace(specimen_retired=False, best_err=2.0),
                          cfg=LawSettings.shipped())
    # the error (2 %) is within 3 x the fit's residual (1 %): the trust guard refuses, nothing after it runs
    assert choose(Trial(law=law, leaves=0.1)).name == "trust" and calls == ["fit"]
    law.st.best_err, calls[:] = 5.0, []
    assert choose(Trial(law=law, leaves=0.1)) is None and calls == ["fit", "start", "step"]
    assert choose(Trial(law=law, leaves=0.9)).name == "step"
    law.st.specimen_retired, calls[:] = True, []
    assert choose(Trial(law=law, leaves=0.1)).name == "not retired" and calls == []
