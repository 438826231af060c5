"""Traffic that reacts: a CommonRoad file's vehicles co-simulated in SUMO (``--traffic sumo``).

The map is converted once per file and process by commonroad-sumo (``CR2SumoMapConverter``), and
the loop drives SUMO through libsumo, one SUMO step per control step (``sim.sample_time_s``):

* **Who.** Every vehicle of the file (car, truck, bus, motorcycle, taxi, priority vehicle) whose
  first state lies within ``traffic.map_match_m`` of a SUMO lane. Pedestrians, cyclists, static
  obstacles and vehicles off the map stay as recorded; SUMO's drivers do not see them.
* **Entry.** At its recorded first state (or the one at run time 0): position, heading, speed.
* **Driving.** Toward where its recording went (the roads it crossed, then on for
  ``traffic.route_extension_m``), at its recorded speed and in its recorded lane while the recording
  lasts (``traffic.follow_recording``), SUMO's car-following and lane-changing models keeping it
  safe behind what is ahead, our car too; after the recording, SUMO's model at the recording's top
  speed.
* **Our car** is a SUMO vehicle on the roads its path runs on, moved every step to where the plant
  will have put it one step on (``moveToXY``), so SUMO's drivers brake for it, inside junctions
  too. SUMO's reply to our step ``k`` is the road users' state at ``k + 1``: a reaction time of one
  control step. Its shadow stands on the lane beside that its footprint reaches into, and its
  length is in its lane's units (:meth:`SumoTraffic._move_shadow`,
  :meth:`SumoTraffic._ego_length_in_lane_units`).
* **What is known in advance.** Nothing of the simulation: the live
  :class:`~avctl.road.traffic.Traffic` holds each vehicle's states up to the present only. The
  planner predicts from the present and the file's recordings
  (:class:`avctl.planning.prediction.IntentFutures`, or ``PresentFutures``: ``traffic.prediction``).
* **Failures.** A map that does not convert, or SUMO that does not start: recorded traffic
  (:func:`open_traffic`). SUMO failing during the run: every vehicle as recorded from then on.

Faults of commonroad-sumo 2025.1.4 and libsumo 1.28 worked around (each tested):

1. Its traffic generator fails on files of the 2018b format (positions given as shapes): we insert
   vehicles ourselves, from the states avctl has already read.
2. Its map matching (``map_matching_delta=5``) drops vehicles: we match each vehicle's own states
   with SUMO's ``convertRoad``, on lanes that run its way (a junction's internal lane counts as the
   roads it joins).
3. It computes ``departPos`` from a vehicle's centre, where SUMO reads the front bumper: we place
   each vehicle's front bumper where the recording has it (one step on: a ``moveToXY`` takes effect
   in the next SUMO step).
4. Its loop's ``setSpeed(v0)`` at t = 0 stays in force (cars never speed up again): a speed set by
   us is the recorded one of that step, and released (``setSpeed(-1)``) when the recording ends.
5. ``overwrite_speed_limit`` puts 130 km/h on every lane (``None`` gives some lanes 0 m/s): we keep
   it, and cap each vehicle's own speed at its recording's top speed instead.
6. Routes end where the recording ends, so cars vanish at a stop line: ours go on.
7. netconvert is looked up on ``PATH`` or ``SUMO_HOME``: both are set from the ``eclipse-sumo``
   package itself (no system SUMO).
8. libsumo has one simulation per process, and it crashes (segmentation fault) when asked about a
   vehicle that has left or that a ``moveToXY`` has not yet placed: we ask only about vehicles SUMO
   lists as running that were placed before its last step. Campaign workers are processes, each
   running one simulation at a time, so a local pool and a Dask cluster of process workers both
   work; a Dask worker with several threads must be started with ``--nthreads 1``.
"""

from __future__ import annotations

import contextlib
import copy
import io
import logging
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from avctl.planning.collision import footprint_overlaps
from avctl.road.scenario import Scenario
from avctl.road.traffic import RoadUser, Traffic
from avctl.settings.traffic import TrafficSettings

LOG = logging.getLogger("avctl.traffic")

VEHICLE_KINDS = ("car", "truck", "bus", "motorcycle", "taxi", "priorityvehicle")
"""Road users SUMO drives (CommonRoad's obstacle types, lower case)."""

EGO = "avctl-ego"
"""Our car's id in SUMO."""

SHADOW = "avctl-ego-shadow"
"""Our car's second SUMO vehicle: on the neighbouring lane its footprint reaches into, else beside
it on its own (:meth:`SumoTraffic._move_shadow`)."""

INTO_LANE_M = 0.1
"""A footprint this far over its lane's edge reaches into the next lane [m]."""

EGO_ROUTE_STEP_M = 2.0
"""Our car's path is matched to SUMO's roads at points this far apart [m]."""

LANE_EVERY_STEPS = 3
"""A vehicle's recorded lane is looked up this often (every 0.3 s at 0.1 s steps): a lane change
takes SUMO a second or more, and each lookup costs a map search."""


class TrafficUnavailable(RuntimeError):
    """SUMO cannot run this file's traffic (not installed, or the map does not convert)."""


def _sumo() -> Any:
    """libsumo, with SUMO's own binaries (netconvert) found from the eclipse-sumo package."""
    try:
        import sumo
    except ImportError:
        raise TrafficUnavailable("SUMO is not installed (pip install 'avctl[sumo]')") from None
    home = str(sumo.SUMO_HOME)
    os.environ["SUMO_HOME"] = home  # fault 7: netconvert and SUMO's data, from the package
    binaries = os.path.join(home, "bin")
    if binaries not in os.environ.get("PATH", "").split(os.pathsep):
        os.environ["PATH"] = binaries + os.pathsep + os.environ.get("PATH", "")
    with contextlib.redirect_stdout(io.StringIO()):  # its import prints a pyarrow version notice
        import libsumo
    return libsumo


_NETWORKS: dict[tuple[str, int], Path] = {}


def sumo_network(cr: Any) -> Path:
    """The SUMO network of a CommonRoad map, converted once per process (0.2-1.6 s)."""
    key = (str(cr.scenario_id), len(cr.lanelet_network.lanelets))
    if key in _NETWORKS and _NETWORKS[key].is_file():
        return _NETWORKS[key]
    _sumo()
    from commonroad_sumo.cr2sumo.map_converter.map_converter import CR2SumoMapConverter, CR2SumoMapConverterConfig

    folder = Path(tempfile.mkdtemp(prefix="avctl-sumo-"))
    import atexit

    atexit.register(shutil.rmtree, folder, True)
    conf = CR2SumoMapConverterConfig.from_scenario(cr)  # fault 5: its 130 km/h on every lane kept
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            project = CR2SumoMapConverter(cr, conf).create_sumo_files(folder)
    except Exception as exc:  # noqa: BLE001 - their converter's failure: recorded traffic instead
        raise TrafficUnavailable(f"the map does not convert to SUMO ({type(exc).__name__}: {exc})"[:300]) from None
    nets = sorted(folder.glob("*.net.xml"))
    if project is None or not nets:
        raise TrafficUnavailable("the map does not convert to SUMO (netconvert produced no network)")
    _NETWORKS[key] = nets[0]
    return nets[0]


@dataclass
class _Driven:
    """One vehicle SUMO drives: its live road user (states filled in as the run goes) and what its
    recording asks of it."""

    live: RoadUser
    recorded: RoadUser
    enter_step: int
    top_speed: float
    sumo_id: str
    entered: bool = False
    gone: bool = False
    replayed: bool = False
    """Taken out of SUMO, driving as recorded (:meth:`SumoTraffic._replay`)."""


def _sumo_angle(psi: float) -> float:
    """SUMO's heading: degrees clockwise from north."""
    return (90.0 - math.degrees(psi)) % 360.0


class SumoTraffic:
    """A scenario's road users with SUMO driving its vehicles (see the module doc).

    ``traffic`` is the live :class:`~avctl.road.traffic.Traffic` the controller, the planner and the
    collision judge read; :meth:`step` moves our car in SUMO and advances it one control step."""

    def __init__(self, scenario: Scenario, settings: TrafficSettings, seed: int, ts: float,
                 car_length_m: float, car_width_m: float, car_front_m: float) -> None:  # fmt: skip
        if scenario.source is None:
            raise TrafficUnavailable("SUMO traffic needs a CommonRoad file")
        self.ls = _sumo()
        t0 = time.perf_counter()
        net = sumo_network(scenario.source[0])
        self.convert_s = time.perf_counter() - t0
        self.settings, self.ts = settings, ts
        self.car = (car_length_m, car_width_m, car_front_m)
        self.recorded = scenario.traffic
        self._joins: dict[str, tuple[str, str]] | None = None
        self._start(net, seed)
        self.n = int(math.ceil(scenario.duration_s / ts - 1e-9)) + 2
        self.grid = np.arange(self.n) * ts
        file_ids = {int(o.obstacle_id) for o in scenario.source[0].dynamic_obstacles}
        self.driven: list[_Driven] = []
        kept: list[RoadUser] = []
        for user in self.recorded.users:
            d = self._drivable(user) if user.id in file_ids else None
            if d is None:
                kept.append(user)
            else:
                self.driven.append(d)
        self.skip = frozenset(d.live.id for d in self.driven)
        self.traffic = Traffic((*kept, *(d.live for d in self.driven)), self._collision, self.skip)
        self.step_ms: list[float] = []
        self.failure = ""
        self.ego_lane = ""  # the lane SUMO has our car on
        self.stretches: dict[str, float] = {}  # lanes' length over their shape's (:meth:`_stretch`)
        self.ego_in_sumo = self._add_ego(scenario)
        self._enter_at(0)

    # -- set-up ---------------------------------------------------------------------------------

    def _start(self, net: Path, seed: int) -> None:
        ls, st = self.ls, self.settings
        with contextlib.suppress(Exception):  # fault 8: one simulation a process; a left-over one ends
            ls.close()
        ls.start([
            "sumo", "-n", str(net), "--step-length", f"{self.ts}", "--seed", str(seed % 2**31),  # its seed: an int
            "--no-step-log", "true", "--no-warnings", "true", "--collision.action", "none",
            "--time-to-teleport", "-1", "--carfollow.model", st.car_follow_model,
        ])  # fmt: skip
        ls.vehicletype.copy("DEFAULT_VEHTYPE", "avctl-car")
        ls.vehicletype.setImperfection("avctl-car", st.sigma)
        ls.vehicletype.setTau("avctl-car", st.tau_s)
        ls.vehicletype.setAccel("avctl-car", st.accel_mps2)
        ls.vehicletype.setDecel("avctl-car", st.decel_mps2)
        ls.vehicletype.setEmergencyDecel("avctl-car", max(st.emergency_decel_mps2, st.decel_mps2))
        ls.vehicletype.setSpeedFactor("avctl-car", 1.0)

    def _front(self, x: float, y: float, psi: float, length: float) -> tuple[float, float]:
        return x + 0.5 * length * math.cos(psi), y + 0.5 * length * math.sin(psi)

    def _on_lane(self, x: float, y: float, psi: float | None = None) -> tuple[str, float, int] | None:
        """The SUMO lane nearest a point, if one is within ``map_match_m`` (and, given a heading
        ``psi``, runs within 45 deg of it: not a crossing or an oncoming lane of a junction):
        (edge, position, index)."""
        try:
            edge, pos, index = self.ls.simulation.convertRoad(x, y, False, "passenger")
            lx, ly = self.ls.simulation.convert2D(edge, pos, index)
            along = None if psi is None else self.ls.lane.getAngle(f"{edge}_{index}", pos)
        except self.ls.TraCIException:
            return None
        if not edge or math.hypot(lx - x, ly - y) > self.settings.map_match_m:
            return None
        if psi is not None and along is not None:
            if abs(math.remainder(math.radians(90.0 - along) - psi, 2 * math.pi)) > math.pi / 4:
                return None
        return edge, pos, index

    def _drivable(self, user: RoadUser) -> _Driven | None:
        """A vehicle SUMO can drive (see the module doc), with its route added to SUMO, or None."""
        if user.kind.lower() not in VEHICLE_KINDS or user.t_s.size < 2 or user.t_s[-1] < 0:
            return None
        k0 = max(0, int(math.ceil(user.t_s[0] / self.ts - 1e-9)))  # its first control step
        t_enter = k0 * self.ts
        if user.state(t_enter) is None:
            return None
        x, y, psi, _ = _interp(user, t_enter)
        if self._on_lane(*self._front(x, y, psi, user.length_m)) is None:  # off the map: recorded
            return None
        later = user.t_s >= t_enter - 1e-9  # fault 2: the roads its own states lie on, its way
        states = zip(user.x_m[later], user.y_m[later], user.psi_rad[later], strict=True)
        fronts = [(*self._front(px, py, pp, user.length_m), pp) for px, py, pp in states]
        route = self._route(self._edges_along(fronts))
        if not route:
            return None
        sid = f"cr-{user.id}"
        self.ls.route.add(f"route-{sid}", route)
        nan = np.full(self.n, np.nan)
        live = RoadUser(user.id, user.kind, user.length_m, user.width_m, self.grid, nan.copy(), nan.copy(),
                        nan.copy(), nan.copy())  # fmt: skip
        top = float(np.nanmax(user.v_mps[user.t_s >= t_enter - 1e-9]))
        return _Driven(live, user, k0, max(top, 1.0), sid)

    def _edges_along(self, points: list[tuple[float, float, float]]) -> list[str]:
        """The roads (SUMO's edges, in order) that points (x, y, heading) lie on, each on a lane that
        runs its way; a point on a junction's internal lane counts as the roads that lane joins."""
        edges: list[str] = []
        for x, y, psi in points:
            on = self._on_lane(x, y, float(psi))
            if on is None:
                continue
            joined = self._junction_lanes().get(f"{on[0]}_{on[2]}", ()) if on[0].startswith(":") else (on[0],)
            for e in joined:
                if not edges or edges[-1] != e:
                    edges.append(e)
        return edges

    def _junction_lanes(self) -> dict[str, tuple[str, str]]:
        """Each internal (junction) lane of the network -> the edges it leads from and to."""
        if self._joins is None:
            ls = self.ls
            self._joins = {}
            for lane in ls.lane.getIDList():
                if lane.startswith(":"):
                    continue
                for link in ls.lane.getLinks(lane):
                    if link[4]:
                        self._joins[link[4]] = (ls.lane.getEdgeID(lane), ls.lane.getEdgeID(link[0]))
        return self._joins

    def _route(self, edges: list[str]) -> list[str]:
        """The edges through ``edges`` (SUMO's shortest connections between them), then on along
        the straightest successors for ``route_extension_m`` (fault 6)."""
        if not edges:
            return []
        ls = self.ls
        route = [edges[0]]
        for e in edges[1:]:
            try:
                leg = list(ls.simulation.findRoute(route[-1], e).edges)
            except ls.TraCIException:
                leg = []
            if leg:
                route += leg[1:]
        extended = 0.0
        while extended < self.settings.route_extension_m and len(route) < 200:
            nxt = self._successor(route[-1])
            if nxt is None or nxt in route:
                break
            route.append(nxt)
            extended += ls.lane.getLength(f"{nxt}_0")
        return route

    def _successor(self, edge: str) -> str | None:
        """The edge a vehicle reaches from ``edge`` going straight on, else any it can reach."""
        ls = self.ls
        best = None
        for i in range(ls.edge.getLaneNumber(edge)):
            for link in ls.lane.getLinks(f"{edge}_{i}"):
                to = ls.lane.getEdgeID(link[0])
                if best is None or link[6] == "s":
                    best = to
        return best

    def _add_ego(self, scenario: Scenario) -> bool:
        """Our car as a SUMO vehicle on the roads its path runs on (so that SUMO's drivers on them,
        inside junctions too, see it ahead), or False if it starts off SUMO's map."""
        x, y, psi = scenario.initial_pose()
        length, width, front = self.car
        fx, fy = x + front * math.cos(psi), y + front * math.sin(psi)
        on = self._on_lane(fx, fy)
        if on is None:
            LOG.warning("the car starts off SUMO's map: SUMO's drivers do not see it")
            return False
        path = scenario.path
        s = np.arange(0.0, path.length_m, EGO_ROUTE_STEP_M)
        px, py = path.position(s)
        heading = path.heading_at(s)
        route = self._route(self._edges_along(list(zip(px, py, heading, strict=True)))) or [on[0]]
        ls = self.ls
        ls.vehicletype.copy("DEFAULT_VEHTYPE", "avctl-ego")
        ls.route.add("route-ego", route)
        ls.vehicle.add(EGO, "route-ego", typeID="avctl-ego", depart="now")
        ls.vehicle.setLength(EGO, length)
        ls.vehicle.setWidth(EGO, width)
        ls.vehicle.setSpeedMode(EGO, 0)
        ls.vehicle.setLaneChangeMode(EGO, 0)
        ls.vehicle.add(SHADOW, "route-ego", typeID="avctl-ego", depart="now")
        ls.vehicle.setLength(SHADOW, length)
        ls.vehicle.setWidth(SHADOW, width)
        ls.vehicle.setSpeedMode(SHADOW, 0)
        ls.vehicle.setLaneChangeMode(SHADOW, 0)
        v = scenario.v0
        self._move_ego(x + v * self.ts * math.cos(psi), y + v * self.ts * math.sin(psi), psi, v)
        return True

    def _ego_length_in_lane_units(self, running: set[str]) -> None:
        """Our car's length in SUMO as its lane measures it: SUMO places vehicles by lane position,
        and a lane whose ``length`` is not its shape's (netconvert's custom shapes: up to 1.9x on
        the competition's CHN_Cho maps) stretches every gap along it. At the shape's scale, SUMO's
        drivers behind our car saw its rear metres ahead of where it was, and stopped into it."""
        if not self.ego_in_sumo or EGO not in running:  # fault 8: only a vehicle SUMO lists
            return
        lane = self.ls.vehicle.getLaneID(EGO)
        if lane == self.ego_lane:
            return
        self.ego_lane = lane
        stretch = self._stretch(lane) if lane else 1.0
        self.ls.vehicle.setLength(EGO, self.car[0] * stretch)
        self.ls.vehicle.setLength(SHADOW, self.car[0] * stretch)

    def _stretch(self, lane: str) -> float:
        """A lane's length over its shape's [-] (1 on a network whose lanes are drawn to length)."""
        cache = self.stretches
        if lane not in cache:
            shape = np.asarray(self.ls.lane.getShape(lane), dtype=float)
            drawn = float(np.sum(np.hypot(*np.diff(shape, axis=0).T))) if len(shape) > 1 else 0.0
            cache[lane] = self.ls.lane.getLength(lane) / drawn if drawn > 1.0 else 1.0
        return float(cache[lane])

    def _move_ego(self, x: float, y: float, psi: float, v: float) -> None:
        """Our car where the plant put it: on its route where it is on it, anywhere on the map else."""
        front = self.car[2]
        fx, fy = x + front * math.cos(psi), y + front * math.sin(psi)
        ls = self.ls
        for keep_route in (1, 2):
            try:
                ls.vehicle.moveToXY(EGO, "", -1, fx, fy, _sumo_angle(psi), keep_route)
                ls.vehicle.setSpeed(EGO, max(v, 0.0))
                self._move_shadow(fx, fy, psi, v)
                return
            except ls.TraCIException as exc:  # off SUMO's lanes for now: they do not see it there
                LOG.debug("our car not moved in SUMO (keepRoute %d): %s", keep_route, exc)

    def _move_shadow(self, fx: float, fy: float, psi: float, v: float) -> None:
        """Our car's shadow (:data:`SHADOW`) on the lane beside its own that its footprint reaches
        into (a lane change, a car off its lane's centre), at its front bumper's place along the
        road; else at our car itself. Without SUMO's sublane model a vehicle holds one lane: our
        car across two was seen on one only, and a car passing on the other drove into it
        (CHN_Cho-1_4, our car 2.4 m off its lane's centre)."""
        ls = self.ls
        sx, sy, lane = fx, fy, -1
        try:
            edge, pos, index = ls.simulation.convertRoad(fx, fy, False, "passenger")
            if edge and not edge.startswith(":"):
                side = self._reaches_into(edge, pos, index, fx, fy)
                if side:
                    lane = index + side
                    sx, sy = ls.simulation.convert2D(edge, pos, lane)
        except ls.TraCIException:
            lane = -1
        try:
            ls.vehicle.moveToXY(SHADOW, "", lane, sx, sy, _sumo_angle(psi), 1)
            ls.vehicle.setSpeed(SHADOW, max(v, 0.0))
        except ls.TraCIException as exc:
            LOG.debug("our car's shadow not moved in SUMO: %s", exc)

    def _reaches_into(self, edge: str, pos: float, index: int, fx: float, fy: float) -> int:
        """+1 (left) or -1 (right): the lane of ``edge`` beside lane ``index`` that our car's
        footprint, its front bumper's middle at (fx, fy), reaches :data:`INTO_LANE_M` into; else 0."""
        ls = self.ls
        lane = f"{edge}_{index}"
        cx, cy = ls.simulation.convert2D(edge, pos, index)
        along = math.radians(90.0 - ls.lane.getAngle(lane, pos))
        offset = -(fx - cx) * math.sin(along) + (fy - cy) * math.cos(along)  # left of the lane's centre [m]
        spare = 0.5 * ls.lane.getWidth(lane) - 0.5 * self.car[1] + INTO_LANE_M
        if offset > spare and index + 1 < ls.edge.getLaneNumber(edge):
            return 1
        if offset < -spare and index > 0:
            return -1
        return 0

    # -- the run --------------------------------------------------------------------------------

    def step(self, k: int, x: float, y: float, psi: float, v: float) -> None:
        """Our car at control step ``k`` (its CG's pose [m, rad] and speed [m/s]) into SUMO, SUMO on
        to step ``k + 1``, and the vehicles whose recording begins then onto its roads. Should SUMO
        fail, the run goes on with every vehicle as recorded from then on (``traffic_failure``)."""
        if self.failure:
            return
        try:
            self._step(k, x, y, psi, v)
        except Exception as exc:  # noqa: BLE001 - SUMO's failure: the run goes on, recorded, and says so
            self.failure = f"at t = {(k + 1) * self.ts:.2f} s: {type(exc).__name__}: {exc}"[:300]
            LOG.warning("SUMO failed %s; the road users drive as recorded from then on", self.failure)
            for d in self.driven:
                if not d.replayed:
                    self._replay(d, k + 1)
            self.close()

    def _step(self, k: int, x: float, y: float, psi: float, v: float) -> None:
        w0 = time.perf_counter()
        ls = self.ls
        running = set(ls.vehicle.getIDList())
        for d in self.driven:
            if not d.entered or d.gone or d.enter_step >= k:  # placed for step k: SUMO places it now
                continue
            if d.sumo_id not in running:  # it has left SUMO's map
                d.gone = True
            elif self.settings.follow_recording:
                self._follow(d, k)
        if self.ego_in_sumo:  # where it will be at k + 1, as SUMO's vehicles will be after the step
            self._move_ego(x + v * self.ts * math.cos(psi), y + v * self.ts * math.sin(psi), psi, v)
        ls.simulationStep()
        running = set(ls.vehicle.getIDList())
        self._ego_length_in_lane_units(running)
        for d in self.driven:
            if d.entered and not d.gone and d.enter_step <= k and d.sumo_id in running:
                self._read(d, k + 1)
                if d.enter_step == k and self._misplaced(d, k + 1):
                    self._replay(d)
                    LOG.info("road user %s: SUMO placed it off its recording; it drives as recorded", d.live.id)
        self._enter_at(k + 1)
        self.step_ms.append(1e3 * (time.perf_counter() - w0))

    def _enter_at(self, k: int) -> None:
        """The vehicles whose recording begins at control step ``k``: their recorded state there, and
        SUMO told to place them where the recording has them one step on (a ``moveToXY`` takes
        effect in the next SUMO step; fault 3: by the front bumper)."""
        ls = self.ls
        for d in self.driven:
            if d.entered or d.gone or d.enter_step != k:
                continue
            u = d.recorded
            x, y, psi, v = _interp(u, k * self.ts)
            nx, ny, npsi, _ = _interp(u, (k + 1) * self.ts)
            fx, fy = self._front(nx, ny, npsi, u.length_m)
            ls.vehicle.add(d.sumo_id, f"route-{d.sumo_id}", typeID="avctl-car", depart="now",
                           departSpeed=f"{max(v, 0.0):.3f}")  # fmt: skip
            ls.vehicle.setLength(d.sumo_id, u.length_m)
            ls.vehicle.setWidth(d.sumo_id, u.width_m)
            ls.vehicle.setMaxSpeed(d.sumo_id, d.top_speed)
            try:  # onto the nearest lane of its route that runs its way (SUMO weighs the heading)
                ls.vehicle.moveToXY(d.sumo_id, "", -1, fx, fy, _sumo_angle(npsi), 1)
            except ls.TraCIException:
                ls.vehicle.remove(d.sumo_id)
                d.gone = True
                continue
            if self.settings.follow_recording:
                ls.vehicle.setSpeed(d.sumo_id, max(v, 0.0))
            d.entered = True
            live = d.live
            live.x_m[k], live.y_m[k], live.psi_rad[k], live.v_mps[k] = x, y, psi, v

    def _follow(self, d: _Driven, k: int) -> None:
        """While its recording lasts: its recorded speed of step ``k + 1`` as the speed it aims at
        (SUMO's safe speed still bounds it), and its recorded lane; then SUMO's own (fault 4)."""
        ls, u = self.ls, d.recorded
        t = (k + 1) * self.ts
        if t > u.t_s[-1] + 1e-9:
            if k * self.ts <= u.t_s[-1] + 1e-9:
                ls.vehicle.setSpeed(d.sumo_id, -1.0)
            return
        x, y, psi, v = _interp(u, t)
        ls.vehicle.setSpeed(d.sumo_id, max(v, 0.0))
        if (k - d.enter_step) % LANE_EVERY_STEPS:
            return
        on = self._on_lane(*self._front(x, y, psi, u.length_m))
        if on is not None and on[0] == ls.vehicle.getRoadID(d.sumo_id) and on[2] != ls.vehicle.getLaneIndex(d.sumo_id):
            ls.vehicle.changeLane(d.sumo_id, on[2], 1.0)

    def _misplaced(self, d: _Driven, k: int) -> bool:
        """Whether SUMO placed a vehicle farther than ``map_match_m`` from its recording (one that
        starts inside a junction can be put on its route's first road beyond it)."""
        x, y, _, _ = _interp(d.recorded, k * self.ts)
        return bool(math.hypot(d.live.x_m[k] - x, d.live.y_m[k] - y) > self.settings.map_match_m)

    def _replay(self, d: _Driven, from_step: int | None = None) -> None:
        """Take a vehicle out of SUMO and let it drive as recorded from ``from_step`` on (default:
        from its entry); SUMO's drivers no longer see it."""
        with contextlib.suppress(Exception):
            self.ls.vehicle.remove(d.sumo_id)
        d.gone, d.replayed = True, True
        u, live = d.recorded, d.live
        k0 = d.enter_step if from_step is None else from_step
        inside = (self.grid >= k0 * self.ts - 1e-9) & (self.grid <= u.t_s[-1] + 1e-9)
        for out, values in zip(
            (live.x_m, live.y_m, live.psi_rad, live.v_mps), _states(u, self.grid[inside]), strict=True
        ):
            out[k0:] = np.nan
            out[inside] = values

    def _read(self, d: _Driven, k: int, domain: Any = None) -> None:
        """A road user's state at step ``k`` from SUMO (``domain``: libsumo's ``vehicle``, the
        default, or ``person``); SUMO's position is the front bumper's middle."""
        if k >= self.n:
            return
        domain, live = domain or self.ls.vehicle, d.live
        fx, fy = domain.getPosition(d.sumo_id)
        psi = math.radians(90.0 - domain.getAngle(d.sumo_id))
        psi = math.remainder(psi, 2 * math.pi)
        half = 0.5 * live.length_m
        live.x_m[k], live.y_m[k] = fx - half * math.cos(psi), fy - half * math.sin(psi)
        live.psi_rad[k], live.v_mps[k] = psi, domain.getSpeed(d.sumo_id)

    def _collision(self, t: float, x: float, y: float, psi: float, length: float, width: float,
                   skip: frozenset[int] = frozenset()) -> RoadUser | None:  # fmt: skip
        """The road user our car's rectangle touches at ``t``: the recorded ones by their own test
        (the drivability checker's), the SUMO-driven ones by their present rectangle."""
        test = self.recorded.collision
        hit = test(t, x, y, psi, length, width, skip=self.skip | skip) if test is not None else None
        if hit is not None:
            return hit
        for d in self.driven:
            state = d.live.state(t)
            if state is None or d.live.id in skip:
                continue
            ox, oy, opsi, _ = state
            if footprint_overlaps(x, y, psi, length, width, ox, oy, opsi, d.live.length_m, d.live.width_m):
                return d.live
        return None

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.ls.close()

    # -- after the run --------------------------------------------------------------------------

    def simulated(self) -> Traffic:
        """The road users as they were simulated: each SUMO-driven vehicle's states from its entry
        to its exit (or the run's end), the others as recorded."""
        users = []
        driven = {d.live.id: d for d in self.driven}
        for user in self.traffic.users:
            d = driven.get(user.id)
            if d is None:
                users.append(user)
                continue
            have = np.flatnonzero(np.isfinite(user.x_m))
            if have.size < 1:
                continue
            breaks = np.flatnonzero(np.diff(have) > 1)
            i = have[: breaks[0] + 1] if breaks.size else have  # from its entry to its exit
            states = (a[i].copy() for a in (self.grid, user.x_m, user.y_m, user.psi_rad, user.v_mps))
            users.append(RoadUser(user.id, user.kind, user.length_m, user.width_m, *states))
        return Traffic(tuple(users), self._collision)

    def metrics(self) -> dict[str, Any]:
        steps = np.asarray(self.step_ms[1:] or self.step_ms or [math.nan])
        return {
            "traffic": "sumo",
            "traffic_sumo_vehicles": sum(not d.replayed for d in self.driven),
            "traffic_recorded_users": len(self.traffic) - len(self.driven) + sum(d.replayed for d in self.driven),
            "traffic_step_median_ms": float(np.median(steps)),
            "traffic_step_p99_ms": float(np.percentile(steps, 99)),
            "traffic_convert_s": self.convert_s,
            **({"traffic_failure": self.failure} if self.failure else {}),
        }


class FolderTraffic(SumoTraffic):
    """A competition folder's own traffic (:mod:`avctl.road.commonroad.interactive`): SUMO runs the
    folder's network and routes, its presimulation first; every vehicle and pedestrian its routes
    insert is a live road user, read from SUMO each step; our car is co-simulated as in
    :class:`SumoTraffic`. The ``.cr.xml``'s vehicles (SUMO's at the start, as the competition wrote
    them) are replaced by SUMO's; its other obstacles stay as given. A road user keeps its
    ``.cr.xml`` id where SUMO's id is one, else takes a new one above the file's ids."""

    def __init__(self, scenario: Scenario, settings: TrafficSettings, seed: int, ts: float,
                 car_length_m: float, car_width_m: float, car_front_m: float) -> None:  # fmt: skip
        from avctl.errors import ScenarioError
        from avctl.road.commonroad.interactive import interactive_folder, route_users

        folder = interactive_folder(settings.sumo_folder)
        self.ls = _sumo()
        self.settings, self.ts, self.convert_s = settings, ts, 0.0
        self.car = (car_length_m, car_width_m, car_front_m)
        self.recorded = scenario.traffic
        self._joins = None
        try:
            folder, self.repaired = self._repaired(folder)
            self._start_folder(folder, seed if folder.seed is None else folder.seed)
        except self.ls.TraCIException as exc:
            why = " ".join(str(exc).split())
            raise ScenarioError(f"{folder.sumo_cfg}: SUMO does not start on it ({why})"[:300]) from None
        self.n = int(math.ceil(scenario.duration_s / ts - 1e-9)) + 2
        self.grid = np.arange(self.n) * ts
        cr = scenario.source[0] if scenario.source is not None else None
        vehicles = {int(o.obstacle_id) for o in cr.dynamic_obstacles
                    if o.obstacle_type.value.lower() in VEHICLE_KINDS} if cr is not None else set()  # fmt: skip
        taken = _ids_in(cr) | {u.id for u in self.recorded.users}
        fresh = max(taken, default=0) + 1
        self.driven = []
        self.persons: set[str] = set()  # SUMO's ids of the pedestrians
        self.removed: set[str] = set()  # SUMO's ids of the vehicles cleared off our car's start
        nan = np.full(self.n, np.nan)
        for ru in route_users(folder):
            uid = int(ru.sumo_id) if ru.sumo_id.isdigit() and int(ru.sumo_id) in vehicles else None
            if uid is None:
                uid, fresh = fresh, fresh + 1
            live = RoadUser(uid, ru.kind, ru.length_m, ru.width_m, self.grid, nan.copy(), nan.copy(), nan.copy(),
                            nan.copy())  # fmt: skip
            self.driven.append(_Driven(live, live, 0, 0.0, ru.sumo_id, entered=True))
            if ru.person:
                self.persons.add(ru.sumo_id)
        kept = [u for u in self.recorded.users if u.id not in vehicles]
        self.skip = frozenset(vehicles | {d.live.id for d in self.driven})
        self.traffic = Traffic((*kept, *(d.live for d in self.driven)), self._collision, self.skip)
        self.step_ms = []
        self.failure = ""
        self.ego_lane, self.stretches = "", {}  # as in SumoTraffic
        with _native_stderr_muted():
            for _ in range(folder.presimulation_steps):  # SUMO's traffic up to the planning problem's time 0
                self.ls.simulationStep()
        self.cleared = self._clear_start(scenario, folder.protection_margin_m)
        self._read_all(0, set(self.ls.vehicle.getIDList()))
        self.ego_in_sumo = self._add_ego(scenario)

    def _clear_start(self, scenario: Scenario, margin_m: float) -> int:
        """Take out of SUMO the vehicles its presimulation left on our car's start or within
        ``margin_m`` ahead of or behind it (SUMO's random departures need not match the
        ``.cr.xml``'s snapshot); how many."""
        x, y, psi = scenario.initial_pose()
        length, width, front = self.car
        ahead = front - 0.5 * length  # the footprint's centre ahead of the CG [m]
        cx, cy = x + ahead * math.cos(psi), y + ahead * math.sin(psi)
        ls, n = self.ls, 0
        running = set(ls.vehicle.getIDList())
        for d in self.driven:
            if d.sumo_id in self.persons or d.sumo_id not in running:
                continue
            fx, fy = ls.vehicle.getPosition(d.sumo_id)
            opsi = math.radians(90.0 - ls.vehicle.getAngle(d.sumo_id))
            half = 0.5 * d.live.length_m
            ox, oy = fx - half * math.cos(opsi), fy - half * math.sin(opsi)
            if footprint_overlaps(cx, cy, psi, length + 2.0 * margin_m, width, ox, oy, opsi, d.live.length_m,
                                  d.live.width_m):  # fmt: skip
                ls.vehicle.remove(d.sumo_id)
                self.removed.add(d.sumo_id)
                n += 1
        return n

    def _repaired(self, folder: Any) -> tuple[Any, int]:
        """The folder with its routes as SUMO 1.28 loads them, and how many were repaired: an edge
        repeated in a row once (the competition's routes list a road once per lanelet of it), a
        gap between two roads filled with SUMO's shortest connection, a route cut where none is.
        SUMO 1.28 refuses such routes, and ``--ignore-route-errors`` leaves the vehicle standing
        at the gap for ever (no teleports): a jam the competition's traffic did not have."""
        import xml.etree.ElementTree as ET

        ls, net = self.ls, folder.options[folder.options.index("--net-file") + 1]
        with contextlib.suppress(Exception):
            ls.close()
        ls.start(["sumo", "-n", net, "--no-step-log", "true", "--no-warnings", "true", "--error-log", os.devnull])
        out = Path(tempfile.mkdtemp(prefix="avctl-routes-"))
        import atexit

        atexit.register(shutil.rmtree, out, True)
        files, n = [], 0
        try:
            for f in folder.route_files:
                tree = ET.parse(f)
                for el in tree.getroot().iter():
                    if el.tag.rsplit("}", 1)[-1] == "route" and el.get("edges") is not None:  # a walk's are not a car's
                        edges = el.get("edges", "").split()
                        fixed = self._connected(edges)
                        if fixed != edges:
                            el.set("edges", " ".join(fixed))
                            n += 1
                files.append(out / Path(f).name)
                tree.write(files[-1])
        finally:
            ls.close()
        options = list(folder.options)
        if "--route-files" in options:
            options[options.index("--route-files") + 1] = ",".join(str(f) for f in files)
        return replace(folder, options=tuple(options), route_files=tuple(files)), n

    def _connected(self, edges: list[str]) -> list[str]:
        """A route's edges with repeats in a row dropped and gaps filled (see :meth:`_repaired`)."""
        ls = self.ls
        route: list[str] = []
        for e in edges:
            if route and route[-1] == e:
                continue
            if route and e not in self._successors(route[-1]):
                try:
                    leg = list(ls.simulation.findRoute(route[-1], e).edges)
                except ls.TraCIException:
                    leg = []
                if not leg:  # no way on: the route ends here
                    break
                route += leg[1:-1]
            route.append(e)
        return route

    def _successors(self, edge: str) -> set[str]:
        ls = self.ls
        try:
            lanes = [f"{edge}_{i}" for i in range(ls.edge.getLaneNumber(edge))]
        except ls.TraCIException:
            return set()
        return {ls.lane.getEdgeID(link[0]) for lane in lanes for link in ls.lane.getLinks(lane)}

    def _start_folder(self, folder: Any, seed: int) -> None:
        ls = self.ls
        with contextlib.suppress(Exception):  # fault 8: one simulation a process; a left-over one ends
            ls.close()
        # As the competition's sumocr ran them: routes SUMO 1.28 finds disconnected (netconvert 1.8's
        # networks) are driven as far as they go, not refused at load.
        ours = {"--step-length": f"{self.ts}", "--seed": str(seed % 2**31), "--no-step-log": "true",
                "--no-warnings": "true", "--collision.action": "none", "--ignore-route-errors": "true"}  # fmt: skip
        sublanes_set = {"--lateral-resolution", "--lanechange.duration"} & set(folder.options[::2])  # exclusive in SUMO
        if folder.lateral_resolution_m > 0 and not sublanes_set:
            ours["--lateral-resolution"] = f"{folder.lateral_resolution_m}"
        theirs = [o for i in range(0, len(folder.options), 2) if folder.options[i] not in ours
                  for o in folder.options[i : i + 2]]  # fmt: skip
        ls.start(["sumo", *theirs, *(o for kv in ours.items() for o in kv)])

    def step(self, k: int, x: float, y: float, psi: float, v: float) -> None:
        """Our car at step ``k`` into SUMO, SUMO on to step ``k + 1``. Should SUMO fail, its road
        users are not known from then on: the failure is the run's ``traffic_failure``."""
        if self.failure:
            return
        w0 = time.perf_counter()
        try:
            if self.ego_in_sumo:
                self._move_ego(x + v * self.ts * math.cos(psi), y + v * self.ts * math.sin(psi), psi, v)
            with _native_stderr_muted():
                self.ls.simulationStep()
            running = set(self.ls.vehicle.getIDList())
            self._ego_length_in_lane_units(running)
            self._read_all(k + 1, running)
        except Exception as exc:  # noqa: BLE001 - SUMO's failure: recorded in the run, never its end
            self.failure = f"at t = {(k + 1) * self.ts:.2f} s: {type(exc).__name__}: {exc}"[:300]
            LOG.warning("SUMO failed %s; its road users are unknown from then on", self.failure)
            self.close()
        self.step_ms.append(1e3 * (time.perf_counter() - w0))

    def _read_all(self, k: int, running: set[str]) -> None:
        """Every road user SUMO has on its map now (``running``: its vehicles), as its state at
        step ``k`` (fault 8: only those SUMO lists as there)."""
        if k >= self.n:
            return
        ls = self.ls
        walking = set(ls.person.getIDList()) if self.persons else set()
        for d in self.driven:
            person = d.sumo_id in self.persons
            if d.sumo_id in (walking if person else running) and d.sumo_id not in self.removed:
                self._read(d, k, ls.person if person else ls.vehicle)

    def metrics(self) -> dict[str, Any]:
        return {
            **super().metrics(),
            "traffic_sumo_vehicles": len(self.driven) - len(self.persons),
            "traffic_sumo_pedestrians": len(self.persons),
            "traffic_recorded_users": len(self.traffic) - len(self.driven),
            "traffic_cleared_at_start": self.cleared,
            "traffic_routes_repaired": self.repaired,
        }


@contextlib.contextmanager
def _native_stderr_muted() -> Any:
    """SUMO's console off for a block: it prints each vehicle that cannot depart yet ("Error: Vehicle
    '38' will not be able to depart ...", the competition's routes on SUMO 1.28) on the process's
    stderr, whatever ``--error-log`` says; SUMO's failures still reach us as exceptions."""
    sys.stderr.flush()
    saved = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def _ids_in(cr: Any) -> set[int]:
    """Every id a CommonRoad scenario uses (lanelets, obstacles, signs, lights, intersections): the ids
    of new road users must not clash with any."""
    if cr is None:
        return set()
    net = cr.lanelet_network
    incomings = [i for section in net.intersections for i in section.incomings]
    groups = (net.lanelets, net.traffic_signs, net.traffic_lights, net.intersections, incomings, cr.obstacles)
    ids = set()
    for group in groups:
        for item in group:
            for name in ("lanelet_id", "traffic_sign_id", "traffic_light_id", "intersection_id", "incoming_id",
                         "obstacle_id"):  # fmt: skip
                if hasattr(item, name):
                    ids.add(int(getattr(item, name)))
    return ids


def _states(user: RoadUser, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A recording's (x, y, psi, v) at times ``t``, linearly interpolated between its states [m, rad, m/s]."""
    psi = np.unwrap(user.psi_rad)
    x, y, h, v = (np.interp(t, user.t_s, a) for a in (user.x_m, user.y_m, psi, user.v_mps))
    return x, y, h, v


def _interp(user: RoadUser, t: float) -> tuple[float, float, float, float]:
    """A recording's state at ``t`` (:func:`_states` at one time)."""
    return tuple(float(a) for a in _states(user, np.asarray(t)))  # type: ignore[return-value]


def open_traffic(scenario: Scenario, settings: TrafficSettings, seed: int, ts: float,
                 car: tuple[float, float, float]) -> tuple[SumoTraffic | None, dict[str, Any]]:  # fmt: skip
    """The co-simulation ``settings.mode`` asks for, and the metrics that say which traffic ran: None
    for recorded traffic; where SUMO cannot run the file (not installed, a map that does not
    convert), a warning and recorded traffic, with the reason in ``traffic_fallback``."""
    if settings.mode != "sumo":
        return None, {"traffic": "recorded"}
    if scenario.source is None:
        why = "not a CommonRoad file: no vehicles to co-simulate"
        LOG.warning("SUMO traffic unavailable, recorded traffic instead: %s", why)
        return None, {"traffic": "recorded", "traffic_fallback": why}
    if settings.sumo_folder:  # a competition folder: its traffic is SUMO's or there is no run
        return FolderTraffic(scenario, settings, seed, ts, *car), {}
    try:
        sim = SumoTraffic(scenario, settings, seed, ts, *car)
    except Exception as exc:  # noqa: BLE001 - SUMO not installed, a map it cannot take: recorded instead
        why = str(exc) if isinstance(exc, TrafficUnavailable) else f"SUMO did not start ({type(exc).__name__}: {exc})"
        LOG.warning("SUMO traffic unavailable, recorded traffic instead: %s", why[:300])
        with contextlib.suppress(Exception):
            _sumo().close()
        return None, {"traffic": "recorded", "traffic_fallback": why[:300]}
    return sim, {}


def simulated_scenario(cr: Any, traffic: Traffic, driven: frozenset[int], step0: int) -> Any:
    """The CommonRoad scenario ``cr`` with each vehicle of ``driven`` as ``traffic`` has it: its
    recorded states before SUMO took it over, the simulated ones after, on the file's time steps
    (what ``traffic.xml`` holds, and CommonRoad's checker judges the solution against)."""
    from commonroad.geometry.shape import Rectangle
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.state import CustomState, InitialState
    from commonroad.scenario.trajectory import Trajectory

    from avctl.road.commonroad import recorded_states

    out = copy.deepcopy(cr)
    dt = float(cr.dt)
    users = {u.id: u for u in traffic.users}
    for oid in sorted(driven):
        old = out.obstacle_by_id(oid)
        user = users.get(oid)
        if user is None or user.t_s.size < 1:  # simulated, never on the map: not in the traffic
            if old is not None:
                out.remove_obstacle(old)
            continue
        t_first = float(user.t_s[0])
        before = [(k, st) for k, st in recorded_states(old) if (k - step0) * dt < t_first - 1e-9] if old else []
        k_from = step0 + int(math.ceil(t_first / dt - 1e-9))
        k_to = step0 + int(math.floor(float(user.t_s[-1]) / dt + 1e-9))
        # A trajectory's states are one a step: the recorded ones only where they run on into the
        # simulated ones (a competition folder's vehicle SUMO inserts later than the file's
        # snapshot has it is SUMO's alone).
        rows = list(before) if before and before[-1][0] == k_from - 1 else []
        for k in range(k_from, k_to + 1):
            rows.append((k, _interp(user, (k - step0) * dt)))
        if len(rows) < 2:
            continue
        states = [CustomState(time_step=k, position=np.array([x, y]), orientation=psi, velocity=v)
                  for k, (x, y, psi, v) in rows]  # fmt: skip
        k, (x, y, psi, v) = rows[0]
        init = InitialState(time_step=k, position=np.array([x, y]), orientation=psi, velocity=v, yaw_rate=0.0,
                            slip_angle=0.0, acceleration=0.0)  # fmt: skip
        shape = old.obstacle_shape if old else Rectangle(user.length_m, user.width_m)
        kind = old.obstacle_type if old else _obstacle_type(ObstacleType, user.kind)
        prediction = TrajectoryPrediction(Trajectory(states[1].time_step, states[1:]), shape)
        if old is not None:
            out.remove_obstacle(old)
        out.add_objects(DynamicObstacle(oid, kind, shape, init, prediction))
    return out


def _obstacle_type(types: Any, kind: str) -> Any:
    """CommonRoad's obstacle type named ``kind`` (case aside), else ``car``."""
    by_name = {t.value.lower(): t for t in types}
    return by_name.get(kind.lower(), types.CAR)


def with_simulated_traffic(scenario: Scenario, sim: SumoTraffic) -> Scenario:
    """The scenario as it was driven: its road users as simulated, its CommonRoad source with them."""
    traffic = sim.simulated()
    source = scenario.source
    step0 = scenario.goal.step0 if scenario.goal is not None else 0
    if source is not None:
        source = (simulated_scenario(source[0], traffic, sim.skip, step0), *source[1:])
    return replace(scenario, traffic=traffic, source=source)
