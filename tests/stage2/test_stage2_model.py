"""Model pieces: constants and GADEN conversion, gases, sources, wind interpolation,
buoyancy, CFL warning, concentration kernels."""

import math

import numpy as np
import pytest

from plumebench.errors import ConfigError
from plumebench.formats.grid import OBSTACLE, Grid
from plumebench.formats.windfile import WindData
from plumebench.stage2_dispersion import concentration, kernels
from plumebench.stage2_dispersion.config import DispersionConfig, SourceConfig
from plumebench.stage2_dispersion.gases import GAS_NAMES, canonical_gas, gaden_gas_id, specific_gravity
from plumebench.stage2_dispersion.model import (
    air_molar_density, buoyancy_coefficient, filament_moles, from_gaden)
from plumebench.stage2_dispersion.simulation import CFLWarning, Simulation


def test_filament_moles_matches_gaden_worked_value():
    # GADEN: n_air = 4.089e-5 mol/cm^3 at 1 atm, 298 K; Q = 6.44e-6 mol for C0 = 10, sigma0 = 10 cm
    assert air_molar_density(298.0, 101325.0) == pytest.approx(40.89, rel=1e-3)
    assert filament_moles(10.0, 0.10, 298.0, 101325.0) == pytest.approx(6.44e-6, rel=2e-3)


def test_from_gaden_converts_units():
    p = from_gaden(filament_initial_std=10, filament_growth_gamma=10, filament_noise_std=0.02, time_step=0.1,
                   ppm_filament_center=10, num_filaments_sec=10, temperature=298, pressure=1)
    assert p["sigma0"] == pytest.approx(0.1) and p["gamma"] == pytest.approx(1e-3)
    assert p["eddy_diffusivity"] == pytest.approx(0.02 ** 2 / 0.2)
    assert p["pressure"] == pytest.approx(101325.0) and p["rate"] == 10 and p["dt"] == 0.1
    # the same walk variance per second at any of our dt
    k = p["eddy_diffusivity"]
    for dt in (0.05, 0.1, 0.5):
        assert (math.sqrt(2 * k * dt)) ** 2 / dt == pytest.approx(0.02 ** 2 / 0.1)


def test_gas_table_is_gaden_player_order():
    assert GAS_NAMES[:4] == ("ethanol", "methane", "hydrogen", "propanol")
    assert gaden_gas_id("acetone") == 6 and gaden_gas_id("CO2") == 11 and gaden_gas_id("co") == 12
    assert specific_gravity("Butane") == pytest.approx(2.0061)
    with pytest.raises(ConfigError, match="unknown gas 'xenon' .*ethanol, methane"):
        canonical_gas("xenon")


def test_buoyancy_matches_gaden_figures_and_is_off_by_default():
    # docs/design.md "GADEN filament simulator": at 20 ppm methane rises at +0.31 m/s, ethanol sinks at -0.026 m/s
    assert buoyancy_coefficient(specific_gravity("methane")) * 20 == pytest.approx(0.31, abs=0.005)
    assert buoyancy_coefficient(specific_gravity("ethanol")) * 20 == pytest.approx(-0.026, abs=0.002)
    assert DispersionConfig().buoyancy is False


def _room(shape=(30, 30, 30), h=0.1, wind=(0.0, 0.0, 0.0)):
    grid = Grid((0.0, 0.0, 0.0), h, shape)
    occ = np.zeros(shape, dtype=np.uint8)
    vel = np.zeros((1,) + shape + (3,), dtype=np.float32)
    vel[...] = wind
    return grid, occ, vel


def test_buoyancy_lifts_light_gas(s2):
    grid, occ, vel = _room()
    src = [SourceConfig(position=(1.5, 1.5, 0.5), gas="hydrogen", rate=20.0, c0_ppm=20.0)]
    sim = Simulation(WindData(grid, occ, vel), src, DispersionConfig(buoyancy=True, duration=2.0, gamma=0.0))
    sim.advance_to_step(10)
    z = sim.live_positions()[:, 2]
    # 20 ppm hydrogen: v = 0.64 m/s; the oldest filaments rose ~0.64 m in 1 s
    assert z.max() == pytest.approx(0.5 + 0.64 * 1.0, abs=0.03) and np.all(z >= 0.5)


def test_sources_sample_inside_shape_and_never_in_solids():
    grid, occ, vel = _room()
    occ[15:, :, :] = OBSTACLE  # half the box source is inside an obstacle
    srcs = [SourceConfig(position=(1.45, 1.5, 1.5), shape="box", size=(0.6, 0.4, 0.2), rate=500.0),
            SourceConfig(position=(1.0, 1.0, 1.0), shape="sphere", radius=0.3, rate=500.0)]
    sim = Simulation(WindData(grid, occ, vel), srcs, DispersionConfig(duration=1.0))
    sim.step()  # no wind, no walk: the filaments stay where they were released
    p, s = sim.live_positions(), sim.src[: sim.n_live]
    box, ball = p[s == 0], p[s == 1]
    assert len(box) == 50 and len(ball) == 50
    assert np.all(np.abs(box - (1.45, 1.5, 1.5)) <= np.array([0.3, 0.2, 0.1]) + 1e-12)
    assert np.all(box[:, 0] < 1.5)  # resampled out of the obstacle
    assert box[:, 0].min() < 1.25  # spread over the free part
    r = np.linalg.norm(ball - 1.0, axis=1)
    assert np.all(r <= 0.3) and np.median(r) == pytest.approx(0.3 * 0.5 ** (1 / 3), rel=0.15)


def test_cfl_warning():
    grid, occ, vel = _room(wind=(2.0, 0.0, 0.0))
    src = [SourceConfig(position=(1.5, 1.5, 1.5))]
    with pytest.warns(CFLWarning, match="exceeds the cell size"):
        Simulation(WindData(grid, occ, vel), src, DispersionConfig(dt=0.1))
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Simulation(WindData(grid, occ, vel), src, DispersionConfig(dt=0.05, snapshot_interval=0.5))


def test_trilinear_and_nearest_wind_and_time_interpolation():
    shape = (10, 4, 4)
    vel = np.zeros((2,) + shape + (3,), dtype=np.float32)
    vel[0, ..., 0] = np.arange(10, dtype=np.float32)[:, None, None]  # u = i at cell centre i
    vel[1] = vel[0] * 3
    origin = np.zeros(3)
    # x = 0.32 m: between centres 0.25 (u=2) and 0.35 (u=3)
    u_tri = kernels.wind_at(0.32, 0.2, 0.2, vel, 0, 0, 0.0, origin, 10.0, True)[0]
    u_near = kernels.wind_at(0.32, 0.2, 0.2, vel, 0, 0, 0.0, origin, 10.0, False)[0]
    assert u_tri == pytest.approx(2.7) and u_near == pytest.approx(3.0)
    # outer half cell: constant (clamped), at both ends
    assert kernels.wind_at(0.01, 0.2, 0.2, vel, 0, 0, 0.0, origin, 10.0, True)[0] == pytest.approx(0.0)
    assert kernels.wind_at(0.99, 0.2, 0.2, vel, 0, 0, 0.0, origin, 10.0, True)[0] == pytest.approx(9.0)
    # linear in time between two frames
    assert kernels.wind_at(0.32, 0.2, 0.2, vel, 0, 1, 0.25, origin, 10.0, True)[0] == pytest.approx(2.7 * 1.5)


@pytest.mark.parametrize("mode, expected", [("linear", 0.5 * (0.2 + 0.6)), ("nearest", 0.2)])
def test_time_interpolation_modes_move_filaments(mode, expected):
    grid, occ, _ = _room((40, 10, 10))
    vel = np.zeros((2,) + grid.shape + (3,), dtype=np.float32)
    vel[0, ..., 0], vel[1, ..., 0] = 0.2, 0.6
    disp = DispersionConfig(dt=0.1, time_interpolation=mode, duration=1.0)
    sim = Simulation(WindData(grid, occ, vel, frame_interval=2.0), [SourceConfig(position=(0.5, 0.5, 0.5))], disp)
    sim.advance_to_step(10)  # t = 1.0: halfway between frames 0 and 1
    x = sim.live_positions()[0, 0]
    sim.step()
    assert sim.live_positions()[0, 0] - x == pytest.approx(expected * 0.1)


def _brute(fil, c0, sigma0, pts, cutoff):
    f = fil.astype(np.float64)
    s = f[:, 4].astype(int)
    r2 = ((pts[:, None] - f[None, :, :3]) ** 2).sum(-1)
    val = c0[s] * (sigma0[s] / f[:, 3]) ** 3 * np.exp(-r2 / (2 * f[:, 3] ** 2))
    return np.where(r2 <= (cutoff * f[:, 3]) ** 2, val, 0).sum(1)


def test_concentration_kernels_match_brute_force():
    rng = np.random.default_rng(0)
    grid = Grid((-0.5, 0.0, 0.0), 0.1, (20, 15, 8))
    fil = np.column_stack([rng.uniform(-0.5, 1.5, 60), rng.uniform(0, 1.5, 60), rng.uniform(0, 0.8, 60),
                           rng.uniform(0.05, 0.3, 60), rng.integers(0, 2, 60)]).astype(np.float32)
    c0, sigma0 = np.array([10.0, 4.0]), np.array([0.1, 0.05])
    vol = concentration.concentration_on_grid(fil, c0, sigma0, grid, cutoff_sigmas=3.0)
    pts = grid.centers().reshape(-1, 3)
    np.testing.assert_allclose(vol.ravel(), _brute(fil, c0, sigma0, pts, 3.0), rtol=1e-5, atol=1e-7)
    by_gas = concentration.concentration_on_grid(fil, c0, sigma0, grid, source_gas=np.array([0, 1]))
    np.testing.assert_allclose(by_gas.sum(0), vol, rtol=1e-6, atol=1e-7)
    sl = concentration.concentration_on_slice(fil, c0, sigma0, grid, height=0.37, cutoff_sigmas=5.0)
    xy = grid.centers()[:, :, 0].reshape(-1, 3).copy()
    xy[:, 2] = 0.37
    np.testing.assert_allclose(sl.ravel(), _brute(fil, c0, sigma0, xy, 5.0), rtol=1e-5, atol=1e-7)


def test_source_errors_name_the_field():
    grid, occ, vel = _room()
    occ[0:5] = OBSTACLE
    wind = WindData(grid, occ, vel)
    with pytest.raises(ConfigError, match=r"sources\[0\].position: .* outside the grid"):
        Simulation(wind, [SourceConfig(position=(5.0, 1.0, 1.0))], DispersionConfig())
    with pytest.raises(ConfigError, match=r"sources\[1\].position: .* inside a solid cell .*obstacle"):
        Simulation(wind, [SourceConfig(position=(1.0, 1.0, 1.0)), SourceConfig(position=(0.2, 1.0, 1.0))],
                   DispersionConfig())
    occ2 = np.full(grid.shape, OBSTACLE, dtype=np.uint8)
    occ2[10, 10, 10] = 0  # only the centre cell of a 2 m box is free
    with pytest.raises(ConfigError, match=r"sources\[0\]: the box has \(almost\) no free volume"):
        Simulation(WindData(grid, occ2, vel), [SourceConfig(position=(1.05, 1.05, 1.05), shape="box",
                                                            size=(2.0, 2.0, 2.0))], DispersionConfig())
    with pytest.raises(ConfigError, match="duration: must be > 0"):
        Simulation(wind, [SourceConfig(position=(1.0, 1.0, 1.0))], DispersionConfig(), duration=-2.0)


def test_start_stop_and_deterministic_rate():
    grid, occ, vel = _room()
    srcs = [SourceConfig(position=(1.5, 1.5, 1.5), rate=7.0, start=1.0, stop=3.0)]
    sim = Simulation(WindData(grid, occ, vel), srcs, DispersionConfig(duration=4.0))
    sim.advance_to_step(10)
    assert sim.released_count[0] == 0
    sim.advance_to_step(40)
    assert sim.released_count[0] == 14  # 7/s for 2 s, the accumulator carries fractions
