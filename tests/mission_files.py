"""Checks of exported mission files with the field's own readers (imported by the export tests).

``check_wpl`` loads a ``QGC WPL 110`` file with pymavlink's ``mavwp.MAVWPLoader`` (the loader MAVProxy
and pymavlink tools use) and compares every item with the text written and with the route's thinned
waypoints and loiter items; ``check_qgc_plan`` checks a ``.plan`` document against the fields
QGroundControl reads (its developer guide, "Plan File Format": fileType "Plan", version 1,
groundStation; the mission object's required version 2, firmwareType, vehicleType, cruiseSpeed,
hoverSpeed, items, plannedHomePosition [lat, lon, alt] and globalPlanAltitudeMode; items of type
SimpleItem with command, frame, seven params, autoContinue, doJumpId and the altitude fields
AMSLAltAboveTerrain, Altitude, AltitudeMode; geoFence and rallyPoints objects) and with the route.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajopt_sat.geo import to_lonlat

LAT_LON_DEG = 1e-7  # degrees
ALT_M = 0.1  # m


def expected_items(route, world):
    """``(command, lat, lon, p1, p3)`` of the route's navigation items in mission order."""
    lon, lat = to_lonlat(world, route.waypoints)
    by_wp = {lo.after: lo for lo in route.loiters}
    out = []
    for k in range(len(route.waypoints)):
        out.append((16, float(lat[k]), float(lon[k]), 0.0, 0.0))
        if k in by_wp:
            lo = by_wp[k]
            c_lon, c_lat = to_lonlat(world, np.array(lo.center))
            first = float(lo.turns) if lo.seconds is None else float(lo.seconds)
            out.append((lo.command, float(c_lat), float(c_lon), first, lo.signed_radius))
    return out


def check_wpl(path, route, world) -> list:
    """Load ``path`` with pymavlink and check it against its text and ``route``; returns the loaded items."""
    mavwp = pytest.importorskip("pymavlink.mavwp")
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(path))
    rows = [ln.split("\t") for ln in path.read_text().splitlines()[1:]]
    assert n == loader.count() == len(rows)
    items = [loader.wp(i) for i in range(n)]
    for it, row in zip(items, rows):  # what pymavlink read is what was written
        assert it.seq == int(row[0]) and it.current == int(row[1])
        assert it.frame == int(row[2]) and it.command == int(row[3]) and it.autocontinue == int(row[11])
        assert abs(it.x - float(row[8])) <= LAT_LON_DEG and abs(it.y - float(row[9])) <= LAT_LON_DEG
        assert abs(it.z - float(row[10])) <= ALT_M
    assert items[1].command == 178 and items[1].param2 == pytest.approx(route.vehicle.speed, abs=1e-4)
    want = expected_items(route, world)
    nav = items[2:]
    assert len(nav) == len(want)
    for it, (cmd, la, lo, p1, p3) in zip(nav, want):  # and it is the route's thinned mission
        assert it.command == cmd and it.frame == 0  # MAV_FRAME_GLOBAL: altitude above sea level
        assert abs(it.x - la) <= LAT_LON_DEG and abs(it.y - lo) <= LAT_LON_DEG
        assert abs(it.z - route.vehicle.altitude) <= ALT_M
        if cmd == 16:
            assert it.param2 == pytest.approx(route.acceptance, rel=1e-6)
        else:
            assert it.param1 == pytest.approx(p1, abs=1e-6) and it.param3 == pytest.approx(p3, abs=0.01)
    return nav


def check_qgc_plan(doc: dict, route, world) -> list:
    """Check a QGC ``.plan`` document (parsed JSON) field by field; returns its navigation items."""
    assert doc["fileType"] == "Plan" and doc["version"] == 1 and isinstance(doc["groundStation"], str)
    for key in ("geoFence", "rallyPoints"):
        assert isinstance(doc[key], dict) and doc[key]["version"] == 2
    assert doc["geoFence"]["polygons"] == [] and doc["geoFence"]["circles"] == []
    assert doc["rallyPoints"]["points"] == []
    m = doc["mission"]
    assert m["version"] == 2 and m["firmwareType"] in (0, 3, 12) and m["vehicleType"] == 1  # fixed wing
    assert m["globalPlanAltitudeMode"] == 2  # absolute (AMSL)
    assert m["cruiseSpeed"] == pytest.approx(route.vehicle.speed) and m["hoverSpeed"] > 0
    home = m["plannedHomePosition"]
    assert len(home) == 3 and all(isinstance(c, float) and math.isfinite(c) for c in home)
    items = m["items"]
    assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
    for it in items:
        assert it["type"] == "SimpleItem" and isinstance(it["autoContinue"], bool)
        assert isinstance(it["command"], int) and isinstance(it["frame"], int)
        assert len(it["params"]) == 7 and all(p is None or isinstance(p, (int, float)) for p in it["params"])
    assert items[0]["command"] == 178 and items[0]["params"][1] == pytest.approx(route.vehicle.speed)
    nav = items[1:]
    want = expected_items(route, world)
    assert len(nav) == len(want)
    for it, (cmd, la, lo, p1, p3) in zip(nav, want):
        assert it["command"] == cmd and it["frame"] == 0
        assert it["AltitudeMode"] == 2 and it["AMSLAltAboveTerrain"] is None  # absolute (AMSL)
        assert it["Altitude"] == pytest.approx(route.vehicle.altitude, abs=ALT_M)
        prm = it["params"]
        assert abs(prm[4] - la) <= LAT_LON_DEG and abs(prm[5] - lo) <= LAT_LON_DEG
        assert prm[6] == pytest.approx(route.vehicle.altitude, abs=ALT_M)
        if cmd == 16:
            assert prm[1] == pytest.approx(route.acceptance) and prm[3] is None  # yaw unchanged
        else:
            assert prm[0] == pytest.approx(p1) and prm[2] == pytest.approx(p3) and prm[3] == 1
    return nav
