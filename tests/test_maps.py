"""Map generators, the shipped maps, map files and quick-look plots."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from trajopt_sat import maps
from trajopt_sat.maps import (
    CH3_ALT_MAX,
    CH3_ALT_MIN,
    CH3_STARTS,
    CH3_WIDTH,
    PARK_MAIN_CAMP,
    PARK_STARTS,
    PARK_WIDTH,
    builtin_map,
    generate_ch3_map,
    generate_park_map,
    threat_sites_ch3,
)
from trajopt_sat.units import FT, MILE, NMI
from trajopt_sat.world import Terrain, World


@pytest.fixture(scope="module")
def ch3() -> World:
    return generate_ch3_map()


@pytest.fixture(scope="module")
def park() -> World:
    return generate_park_map()


def _same(a: World, b: World, tol: float = 0.0) -> bool:
    """The same map: terrain, masks, roads' count, cell size and name equal, altitudes and road vertices
    equal within ``tol`` m (0: to the bit). A map regenerated under another NumPy/SciPy build or CPU differs
    from the stored one in the last bits (seen: 9e-13 m)."""
    def near(x, y):
        return x.shape == y.shape and (np.array_equal(x, y) if tol == 0 else np.allclose(x, y, rtol=0.0, atol=tol))

    return (
        np.array_equal(a.terrain, b.terrain)
        and near(a.altitude, b.altitude)
        and np.array_equal(a.road_mask, b.road_mask)
        and len(a.roads) == len(b.roads)
        and all(near(r, s) for r, s in zip(a.roads, b.roads))
        and a.cell_size == b.cell_size
        and a.name == b.name
    )


def _on_boundary(p: np.ndarray, world: World, tol: float) -> bool:
    x, y = p
    return min(x, world.width - x, y, world.height - y) <= tol and world.contains(p)


# ------------------------------------------------------------------ determinism
def test_generators_are_deterministic(ch3, park):
    assert _same(ch3, generate_ch3_map(3))
    assert _same(park, generate_park_map(5))
    other = generate_ch3_map(4)
    assert not np.array_equal(ch3.altitude, other.altitude)
    assert not np.array_equal(ch3.terrain, other.terrain)
    assert not np.array_equal(park.terrain, generate_park_map(6).terrain)


def test_shipped_maps_equal_generators(ch3, park):
    for name, gen in (("ch3", ch3), ("park", park)):
        shipped = builtin_map(name)
        np.testing.assert_array_equal(shipped.terrain, gen.terrain)
        np.testing.assert_allclose(shipped.altitude, gen.altitude, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(shipped.road_mask, gen.road_mask)
        assert len(shipped.roads) == len(gen.roads)
        for r, s in zip(shipped.roads, gen.roads):
            np.testing.assert_allclose(r, s, rtol=0, atol=1e-9)
        assert shipped.cell_size == pytest.approx(gen.cell_size)
        assert shipped.name == name
    assert builtin_map("ch3") is builtin_map("ch3")  # cached


def test_builtin_map_unknown_name():
    with pytest.raises(ValueError, match=r"'moon'.*ch3.*park"):
        builtin_map("moon")


# ------------------------------------------------------------------ Chapter 3 map
def test_ch3_geometry_and_altitude(ch3):
    assert ch3.shape == (162, 162)
    assert ch3.width == pytest.approx(60 * NMI)
    assert ch3.height == pytest.approx(CH3_WIDTH)
    assert abs(ch3.altitude.min() - 2808 * FT) < 1e-6
    assert abs(ch3.altitude.max() - 9295 * FT) < 1e-6
    assert CH3_ALT_MIN == pytest.approx(2808 * FT) and CH3_ALT_MAX == pytest.approx(9295 * FT)


def test_ch3_terrain_shares(ch3):
    codes, counts = np.unique(ch3.terrain, return_counts=True)
    shares = dict(zip(codes.tolist(), (counts / ch3.terrain.size).tolist()))
    assert set(shares) == {int(Terrain.MOUNTAIN), int(Terrain.DESERT), int(Terrain.FOREST)}
    m = shares[int(Terrain.MOUNTAIN)]
    assert 0.25 <= m <= 0.50
    assert m == max(shares.values())


def test_ch3_mountain_is_one_region_with_low_basins_and_off_the_starts(ch3):
    mountain = ch3.terrain == int(Terrain.MOUNTAIN)
    _, n = ndimage.label(mountain)
    assert n == 1
    alt = ch3.altitude[mountain]
    span = CH3_ALT_MAX - CH3_ALT_MIN
    assert np.mean(alt < CH3_ALT_MIN + 0.1 * span) > 0.05  # low-lying parts
    assert alt.max() > CH3_ALT_MIN + 0.9 * span  # and high peaks
    for x, y, heading in CH3_STARTS:
        assert ch3.terrain_at(np.array([x, y])) != int(Terrain.MOUNTAIN)
        assert heading == pytest.approx(np.pi / 2)
    # reachable: the nearest mountain cell is well within a 200 nmi flight
    c = ch3.cell_centres()[mountain]
    for x, y, _ in CH3_STARTS:
        assert np.hypot(c[:, 0] - x, c[:, 1] - y).min() < 40 * NMI
    assert np.allclose(np.array(CH3_STARTS)[:, :2] / NMI, [[1.25, 1.25], [58.75, 1.25]])


def test_ch3_roads_start_and_end_on_boundary(ch3):
    assert 3 <= len(ch3.roads) <= 6
    assert ch3.road_mask.any()
    for road in ch3.roads:
        assert _on_boundary(road[0], ch3, ch3.cell_size)
        assert _on_boundary(road[-1], ch3, ch3.cell_size)
        assert np.all(ch3.contains(road))


def test_ch3_threat_sites(ch3):
    sites = threat_sites_ch3(ch3)
    assert sites.shape == (6, 2)
    np.testing.assert_array_equal(sites, threat_sites_ch3(generate_ch3_map()))
    assert np.all(ch3.terrain_at(sites) == int(Terrain.MOUNTAIN))
    d = np.hypot(*(sites[:, None, :] - sites[None, :, :]).transpose(2, 0, 1))
    assert d[np.triu_indices(6, 1)].min() >= 8 * NMI
    for x, y, _ in CH3_STARTS:
        assert np.hypot(sites[:, 0] - x, sites[:, 1] - y).min() >= 10 * NMI
    # they sit in the low-lying mountain parts
    mountain_alt = ch3.altitude[ch3.terrain == int(Terrain.MOUNTAIN)]
    assert np.all(ch3.altitude_at(sites) < np.median(mountain_alt))
    with pytest.raises(ValueError, match="threat sites"):
        threat_sites_ch3(ch3, 50)
    with pytest.raises(ValueError, match="n must"):
        threat_sites_ch3(ch3, -1)


# ------------------------------------------------------------------ park
def test_park_terrain_and_trails(park):
    assert park.shape == (120, 120)
    assert park.width == pytest.approx(60 * MILE) and PARK_WIDTH == pytest.approx(60 * MILE)
    shares = {int(c): n / park.terrain.size for c, n in zip(*np.unique(park.terrain, return_counts=True))}
    assert shares[int(Terrain.FOREST)] > 0.5
    assert shares[int(Terrain.WATER)] > 0
    camp = park.terrain == int(Terrain.CAMPSITE)
    lab, n_camps = ndimage.label(camp, structure=np.ones((3, 3)))
    assert 5 <= n_camps <= 8
    assert ndimage.sum(camp, lab, range(1, n_camps + 1)).max() <= 4
    length = park.road_lengths.sum()
    assert 250 * MILE <= length <= 450 * MILE
    # trails keep out of the water (a river crossing or two is allowed)
    assert (park.terrain[park.road_mask] == int(Terrain.WATER)).sum() <= 5
    # the trail network links every campsite
    network = park.road_mask | camp
    nlab, _ = ndimage.label(network, structure=np.ones((3, 3)))
    assert len(set(np.unique(nlab[camp]).tolist())) == 1
    assert park.terrain_at(np.array(PARK_MAIN_CAMP)) == int(Terrain.CAMPSITE)
    for x, y, _ in PARK_STARTS:
        assert np.hypot(x - PARK_MAIN_CAMP[0], y - PARK_MAIN_CAMP[1]) < 2 * MILE
        assert park.contains(np.array([x, y]))
    assert 900 <= park.altitude.min() and park.altitude.max() <= 2600


# ------------------------------------------------------------------ files
def test_save_load_round_trip(ch3, park, tmp_path):
    for w in (ch3, park):
        back = World.load(w.save(tmp_path / f"{w.name}.npz"))
        assert _same(w, back)


def test_bad_arrays_and_files(tmp_path):
    with pytest.raises(ValueError, match=r"\(3, 4\).*\(4, 4\)"):
        World.from_arrays(np.zeros((4, 4), dtype=int), np.zeros((3, 4)), 10.0)
    with pytest.raises(ValueError, match="does not exist"):
        World.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a map")
    with pytest.raises(ValueError, match="junk.npz"):
        World.load(junk)
    other = tmp_path / "other.npz"
    np.savez(other, terrain=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="format"):
        World.load(other)


def test_generator_argument_checks():
    with pytest.raises(ValueError, match="cells"):
        generate_ch3_map(cells=3)
    with pytest.raises(ValueError, match="cells"):
        generate_park_map(cells=2.5)
    small = generate_ch3_map(7, cells=81)
    assert small.shape == (81, 81) and abs(small.altitude.max() - CH3_ALT_MAX) < 1e-6


def test_write_builtin_maps(tmp_path):
    paths = maps.write_builtin_maps(tmp_path)
    assert sorted(p.name for p in paths) == ["ch3_map.npz", "park_map.npz"]
    for p in paths:
        assert p.stat().st_size < 1_000_000
        assert _same(World.load(p), builtin_map(p.name.split("_")[0]), tol=1e-9)


# ------------------------------------------------------------------ plots
def test_plots_render(ch3, park, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import default_unit, plot_altitude, plot_density, plot_world

    assert default_unit(park) == "mi" and default_unit(ch3) == "nmi"
    fig, axs = plt.subplots(1, 3, figsize=(12, 4))
    path = np.array([[1.25, 1.25], [20.0, 30.0], [40.0, 40.0]]) * NMI
    plot_world(ch3, axs[0], paths=[path], threats=(threat_sites_ch3(ch3), 3 * NMI), show_altitude=True)
    assert axs[0].get_xlim()[1] == pytest.approx(60.0)
    plot_altitude(ch3, axs[1])
    plot_density(park, np.full(park.shape, 1.0 / park.terrain.size), axs[2])
    assert axs[2].get_xlim()[1] == pytest.approx(60.0)
    fig.savefig(tmp_path / "maps.png", dpi=40)
    plt.close(fig)
    with pytest.raises(ValueError, match="density has shape"):
        plot_density(park, np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"paths\[0\]"):
        plot_world(park, paths=[np.zeros((3, 3))])
    plt.close("all")


def test_save_figure_writes_and_closes(tmp_path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import save_figure

    for tight_bbox in (False, True):
        fig, ax = plt.subplots()
        ax.plot([0, 1], [0, 1])
        path = save_figure(fig, tmp_path / f"f{tight_bbox}.png", dpi=50, tight_bbox=tight_bbox)
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert not plt.fignum_exists(fig.number)
