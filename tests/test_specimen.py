"""The improved law's physical model of the specimen (rpc.iteration.models.physical)."""

import numpy as np
import pytest

from plant.channels import PLATE_CHANNELS, SPINDLE_CHANNELS
from plant.parameters import load_bus
from plant.signals import TimeHistory
from rpc.iteration import IterationError, IterationSettings, iterate
from rpc.iteration.models import RecordGrid as GreyBox
from rpc.iteration.models.physical import SpecimenModel, fitted_names, load_specimen, bus_with_scales

FS = 1024.0


def _plates(seed, n=6144, amp=0.004):
    """Four road-like plate records (4, n) m: random, 0.5-30 Hz, displacement falling as 1/f,
    at rest at both ends."""
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, 1 / FS)
    X = (rng.normal(size=(4, f.size)) + 1j * rng.normal(size=(4, f.size)))
    X *= np.where((f >= 0.5) & (f <= 30), 1 / np.maximum(f, 0.5), 0)
    x = np.fft.irfft(X, n=n, axis=1)
    t = np.arange(n) / n
    x *= np.sin(np.pi * t) ** 2
    return amp * x / np.max(np.abs(x))


def _grid(n=6144):
    f = np.fft.rfftfreq(n, 1 / FS)
    return GreyBox(n, FS, (f >= 0.5) & (f <= 50))


def test_the_scales_move_the_named_values_only():
    bus = load_bus()
    names = fitted_names(bus)
    assert "lf" not in names and "b_front" not in names          # the geometry is measured
    assert "k_pitch" not in names                                # zero in the file: nothing to scale
    assert {"damper_f_front:rebound", "damper_f_front:bump", "spring_f_rear"} <= set(names)
    same = bus_with_scales(bus, names, np.zeros(len(names)))
    assert same.sprung_mass == bus.sprung_mass
    np.testing.assert_array_equal(same.damper_f_rear, bus.damper_f_rear)
    theta = np.zeros(len(names))
    theta[names.index("damper_f_front:rebound")] = np.log(2.0)
    theta[names.index("sprung_mass")] = np.log(0.5)
    b = bus_with_scales(bus, names, theta)
    reb = bus.damper_v_front > 0
    np.testing.assert_allclose(b.damper_f_front[reb], 2 * bus.damper_f_front[reb])
    np.testing.assert_array_equal(b.damper_f_front[~reb], bus.damper_f_front[~reb])
    assert b.sprung_mass == pytest.approx(0.5 * bus.sprung_mass)
    assert b.front_mass == bus.front_mass and b.lf == bus.lf


def test_the_fit_finds_the_bus_from_a_wrong_nominal_and_predicts_a_change():
    """A bus 'measured' on its plates through a DAQ-like phase lag: fitted from a nominal whose
    every value is 10-25 % off, the model explains the record and predicts the response change
    of new plates within 2 % of the change (the nominal model misses it by over 10 %)."""
    grid = _grid()
    true_bus = load_bus()
    names = fitted_names(true_bus)
    rng = np.random.default_rng(3)
    off = np.log(rng.uniform(1.1, 1.25, len(names)) ** rng.choice([-1, 1], len(names)))
    nominal = bus_with_scales(true_bus, names, off)
    f = np.fft.rfftfreq(grid.n, 1 / FS)
    lag = np.exp(-2j * np.pi * f * 1.5e-3)                       # 1.5 ms: 27 deg at 50 Hz
    truth = SpecimenModel(true_bus, SPINDLE_CHANNELS, grid)
    x1 = _plates(1)
    x2 = x1 + 0.5 * _plates(2)
    Y1 = lag * truth.spectra(truth.inputs(x1))
    dY = lag * truth.spectra(truth.inputs(x2)) - Y1

    def miss(model):
        B1 = model.spectra(model.inputs(x1))
        model.c = model.output_factor([B1], [Y1])
        pred = model.c * (model.spectra(model.inputs(x2)) - B1)
        return np.sqrt(np.sum(np.abs(pred - dY) ** 2) / np.sum(np.abs(dY) ** 2))

    model = SpecimenModel(nominal, SPINDLE_CHANNELS, grid)
    assert miss(model) > 0.10
    res = model.fit([model.inputs(x1)], [Y1], nfev=15)
    assert res < 0.5                                             # % of the responses
    assert miss(model) < 0.02


def test_settings_check_the_specimen_file(tmp_path):
    assert IterationSettings().specimen == "default"
    assert IterationSettings(specimen="none").specimen is None
    assert load_specimen("none") is None and load_specimen("default").name
    bad = tmp_path / "bus.toml"
    bad.write_text("[sprung]\nmass = 3\n")
    with pytest.raises(IterationError, match="specimen model"):
        IterationSettings(specimen=str(bad))
    with pytest.raises(IterationError, match="specimen model"):
        IterationSettings(specimen=str(tmp_path / "missing.toml"))


def test_the_model_serves_bus_channels_and_records_up_to_128_s():
    from rpc.iteration import LawSettings
    from rpc.iteration.laws import RUN_GUARDS, physical_model_for

    law = LawSettings.shipped()
    improved = IterationSettings(method="improved")
    assert physical_model_for(improved, SPINDLE_CHANNELS, 2 ** 17, law) is not None
    assert physical_model_for(improved, SPINDLE_CHANNELS, 2 ** 17 + 1, law) is None
    assert physical_model_for(improved, ("plate_FL_pos",), 1000, law) is None
    assert physical_model_for(IterationSettings(), SPINDLE_CHANNELS, 1000, law) is None       # classic
    assert physical_model_for(IterationSettings(method="improved", specimen="none"), SPINDLE_CHANNELS,
                              1000, law) is None
    # each guard is named and says why it is there
    assert [g.name for g in RUN_GUARDS] == ["improved law", "specimen given", "bus channels", "record length"]
    assert all(len(g.reason) > 20 for g in RUN_GUARDS)


def test_cli_names_a_bad_specimen_file_in_one_line(tmp_path):
    from click.testing import CliRunner
    from rpc.cli import main

    out = tmp_path / "run.h5"
    r = CliRunner().invoke(main, ["iterate", "--method", "improved", "--specimen",
                                  str(tmp_path / "nope.toml"), "-o", str(out)])
    assert r.exit_code != 0 and "specimen model" in r.output
    assert len(r.output.strip().splitlines()) == 1 and not out.exists()


# -- on the rig --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rig_case(short_road_target, ideal_nlc_rig, ideal_nlc_frf):
    # the session's shared target, ideal NLC rig and its FRF (tests/conftest.py)
    return short_road_target, ideal_nlc_rig, ideal_nlc_frf


@pytest.fixture(scope="module")
def two_drives(rig_case):
    """The improved law's first two drives on the rig with its default physical model, and the
    progress lines: one run that two tests read (neither changes it; the progress callback does
    not change the run)."""
    tg, rig, frf = rig_case
    lines = []
    res = iterate(tg.responses, IterationSettings(method="improved", tol_pct=0.01, max_iter=2,
                                                  specimen="default"), frf=frf, controller=rig,
                  progress=lines.append)
    return res, tuple(lines)


@pytest.mark.rig
def test_the_physical_model_lands_the_second_drive_where_the_grey_box_does_not(rig_case, two_drives):
    tg, rig, frf = rig_case
    runs = {"default": two_drives[0],
            "none": iterate(tg.responses, IterationSettings(method="improved", tol_pct=0.01, max_iter=2,
                                                            specimen="none"), frf=frf, controller=rig)}
    lines = two_drives[1]
    # the bus fitted, then the lab's model of the inner loop against plates linear in the drive
    first = next(line for line in lines if line.startswith("iteration 1:") and "max|i|" in line)
    assert "specimen fit" in first and "with the servo model" in first and "linear in the drives" in first
    phys, grey = runs["default"].history, runs["none"].history
    assert phys[0]["model_next"] == "specimen"          # the step from u0 (later ones may fall back)
    assert [h["model_next"] for h in grey] == ["grey-box"] * 2
    assert phys[0]["max_error_pct"] == pytest.approx(grey[0]["max_error_pct"])   # the same u0
    assert phys[1]["max_error_pct"] < 2.0 < grey[1]["max_error_pct"]
    assert phys[1]["max_error_pct"] < 0.5 * grey[1]["max_error_pct"]


@pytest.mark.rig
def test_resume_with_the_physical_model_is_identical(rig_case, tmp_path):
    tg, rig, frf = rig_case
    cfg = lambda n: IterationSettings(method="improved", tol_pct=0.01, max_iter=n)  # noqa: E731
    full = iterate(tg.responses, cfg(3), frf=frf, controller=rig)
    path = tmp_path / "run.h5"
    iterate(tg.responses, cfg(2), frf=frf, controller=rig, state_path=path)
    rest = iterate(tg.responses, cfg(3), controller=rig, state_path=path, resume=True)
    assert [r.error_pct for r in rest.records] == [r.error_pct for r in full.records]
    np.testing.assert_array_equal(rest.drive.data, full.drive.data)
    # another nominal model is another run: refused
    with pytest.raises(IterationError, match="specimen"):
        iterate(tg.responses, IterationSettings(method="improved", tol_pct=0.01, max_iter=3,
                                                specimen="none"),
                controller=rig, state_path=path, resume=True)


@pytest.mark.rig
def test_a_simulator_without_plates_leaves_the_grey_box(rig_case):
    """A rig that does not measure its plates (a custom simulate): the grey-box makes every step."""
    from rpc.iteration import rig_simulator

    tg, rig, frf = rig_case
    sim, _ = rig_simulator(rig, SPINDLE_CHANNELS)
    res = iterate(tg.responses, IterationSettings(method="improved", tol_pct=0.01, max_iter=2),
                  frf=frf, controller=rig, simulate=sim)
    assert [h["model_next"] for h in res.history] == ["grey-box"] * 2
    assert all(c not in PLATE_CHANNELS for c in res.channels)


@pytest.mark.rig
def test_a_rejected_drive_of_the_physical_model_hands_the_steps_to_the_grey_box(rig_case):
    """The rig answers the second drive 1.8 x too strongly: that drive is rejected, and the steps
    after it are the grey-box's (the physical model, which made it, is not trusted again)."""
    from rpc.iteration import rig_simulator

    tg, rig, frf = rig_case
    sim, _ = rig_simulator(rig, SPINDLE_CHANNELS, plates=True)
    calls = []

    def glitch(drive):
        out = sim(drive)
        calls.append(1)
        if len(calls) != 2:
            return out
        data = out.data.copy()
        idx = [out.names.index(c) for c in SPINDLE_CHANNELS]
        data[idx] *= 1.8
        return TimeHistory(data, out.fs, out.names, out.units, meta=out.meta)

    lines = []
    res = iterate(tg.responses, IterationSettings(method="improved", tol_pct=0.01, max_iter=4),
                  frf=frf, controller=rig, simulate=glitch, progress=lines.append)
    h = res.history
    assert [x["accepted"] for x in h][:2] == [True, False]
    assert [x["model_next"] for x in h] == ["specimen", "grey-box", "grey-box", "grey-box"]
    assert any("the grey-box makes the steps from here" in line for line in lines)


@pytest.mark.rig
def test_a_step_over_a_limit_is_halved_before_it_is_refused(rig_case, two_drives):
    """A stroke limit between u0's peak and the full second step's: that drive is not played, the
    improved law halves its step from the same base until the drive is within, and plays it."""
    tg, rig, frf = rig_case
    free = two_drives[0]            # the same settings without a limit: specimen "default" is the default
    p0, p1 = (max(r.limits["peak_position_m"]) for r in free.records)
    assert p1 > p0                                    # the full step reaches further than u0
    limit = 0.5 * (p0 + p1)
    lines = []
    cfg = IterationSettings(method="improved", tol_pct=0.01, max_iter=2,
                            limits={"stroke_fraction": limit / rig.actuator.half_stroke})
    res = iterate(tg.responses, cfg, frf=frf, controller=rig, progress=lines.append)
    halved = [line for line in lines if "the step halved to" in line]
    assert halved and all(line.startswith("iteration 2:") and "position" in line for line in halved)
    assert res.iterations == 2 and res.limits_ok, res.message
    assert res.records[1].step == pytest.approx(0.5 ** len(halved))
    assert max(res.records[1].limits["peak_position_m"]) <= limit
    assert res.records[1].max_error_pct < res.records[0].max_error_pct


def test_the_result_is_the_accepted_drive_of_least_error():
    """The improved law may accept a drive a little worse than its best (the rig's drift) as its
    next base; the result stays the best accepted one.  Classic: the last drive."""
    from types import SimpleNamespace as R

    from rpc.iteration._step import keeps_result, result_iteration

    recs = [R(iteration=1, accepted=True, mean_error_pct=20.0), R(iteration=2, accepted=True, mean_error_pct=0.60),
            R(iteration=3, accepted=True, mean_error_pct=0.64), R(iteration=4, accepted=False, mean_error_pct=0.50),
            R(iteration=5, accepted=True, mean_error_pct=0.58)]
    assert [keeps_result(recs[:k], "improved") for k in range(1, 6)] == [True, True, False, False, True]
    assert result_iteration(recs[:4], "improved") == 2 and result_iteration(recs, "improved") == 5
    assert result_iteration(recs[:3], "classic") == 3
