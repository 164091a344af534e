"""
Generate the SUMO files of an I-80-like highway section with per-driver IDM parameters.

The section is a straight road along +x: a warm-up stretch of ``n_lanes`` mainline lanes, then
the observed area (about 500 m, like the 503 m I-80 study area) in which an on-ramp adds an
auxiliary lane on the right that ends (lane drop) so ramp vehicles must merge, then a short exit
stretch. Lanes are ``LANE_WIDTH_M`` wide and spread to the right of the node line (y = 0), so the
lateral position from the left road edge is simply d = -y.

Every driver gets its own vType: SUMO's IDM (carFollowModel="IDM",
dv/dt = a [1 - (v / v0)^delta - (s* / s)^2], s* = s0 + v T + v dv / (2 sqrt(a b)))
with T = tau, a = accel, b = decel, s0 = minGap and v0 = maxSpeed (speedFactor 1, no deviation,
lane speed limits above every v0), drawn from a seeded numpy Generator and kept as ground truth.
Lane changes are SUMO's own LC2013 model (not MOBIL, so that the estimators are not tested
against their own model), run with a lane-change duration > 0 so that lateral motion is
continuous. Demand swings between near-capacity and free flow (a raised cosine over the run);
the merge queues the ramp, but the mainline does not break down into stop-and-go.

``ScenarioConfig.lateral_model = 'sublane'`` switches to SUMO's sublane model with SL2015:
per-driver lateral speed and acceleration (changes of varied duration), an in-lane wander and a
lane-change eagerness drawn together with the car-following style (``draw_lateral_drivers``),
all kept in the ground truth. The default stays ``'lc2013'`` (the shipped model's data).

This module only writes files (plain XML, then ``netconvert``); running them is ``sumo_sim``.
"""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass, field
import json
import math
import os
from pathlib import Path
import shutil
import subprocess
from xml.sax.saxutils import quoteattr

from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M
import numpy as np

MAINLINE_EDGES = ('warmup', 'observed_up', 'merge', 'observed_down', 'exit')
RAMP_EDGE = 'ramp'
RAMP_LANE = 7  # NGSIM number of the on-ramp / auxiliary lane (I-80)

GROUND_TRUTH_COLUMNS = ('vehicle_id', 'T_s', 'a_mps2', 'delta', 'b_mps2', 's0_m', 'v0_mps',
                        'length_m', 'vtype')
# written after GROUND_TRUTH_COLUMNS by the sublane scenario (see draw_lateral_drivers)
LATERAL_GROUND_TRUTH_COLUMNS = ('eagerness', 'lc_speed_gain', 'lc_assertive', 'lc_cooperative',
                                'max_speed_lat_mps', 'accel_lat_mps2', 'lc_sigma',
                                'wander_sd_m', 'wander_tau_s')


@dataclass
class ScenarioConfig:
    """Geometry, demand and driver/lane-change parameters of one generated scenario."""

    minutes: float = 10.0
    seed: int = 1
    n_lanes: int = 6
    lane_width_m: float = LANE_WIDTH_M
    warmup_m: float = 600.0
    observed_m: float = 500.0
    exit_m: float = 150.0
    merge_start_m: float = 60.0  # along the observed area, where the ramp lane joins
    merge_end_m: float = 260.0  # along the observed area, where the ramp lane ends
    ramp_m: float = 250.0
    speed_limit_mps: float = 45.0  # above every v0, so that v0 alone sets the desired speed
    exit_speed_mps: float = 45.0  # speed limit of the exit stretch; lower it for a bottleneck
    # lanes of the exit stretch; fewer than n_lanes = a lane-drop bottleneck. Measured, 10 min,
    # seed 1: 6 lanes mean speed 23.9 m/s, 2 % of rows below 10 m/s; 4 lanes 11.0 m/s, 56 %
    # (stop-and-go backs up through the observed area), but the forced merges make left changes
    # 11 times as frequent as right ones (I-80: 2.95).
    exit_lanes: int = 6
    # demand per mainline lane, veh/h, raised cosine from high (t = 0) to low (t = period / 2)
    lane_flow_high_vph: float = 1700.0
    lane_flow_low_vph: float = 700.0
    demand_period_min: float = 20.0
    ramp_share: float = 0.07  # ramp flow as a share of the mainline flow
    truck_share: float = 0.04
    # relative weight of the departure lanes, rightmost (SUMO index 0) first
    depart_lane_weights: tuple[float, ...] = (1.6, 1.3, 1.1, 1.0, 0.9, 0.8)
    lane_change_duration_s: float = 3.0
    # LC2013, tuned on the left:right mix of the real I-80 events (tools/sumo_lane_change_stats);
    # lcSpeedGainRight = 1 (SUMO default 0.1) lets drivers change right for speed, as in the US
    lc_params: dict[str, float] = field(default_factory=lambda: {
        'lcStrategic': 1.0, 'lcCooperative': 1.0, 'lcSpeedGain': 1.0, 'lcSpeedGainRight': 1.0,
        'lcKeepRight': 3.0, 'lcOvertakeRight': 0.0, 'lcAssertive': 1.0})
    # 'lc2013': LC2013 with one fixed lane-change duration and lane centres kept exactly (the
    # first scenario); 'sublane': SUMO's sublane model with SL2015, per-driver lateral speed,
    # lateral imperfection and lane-change eagerness (see draw_lateral_drivers)
    lateral_model: str = 'lc2013'
    lateral_resolution_m: float = 0.9  # sublane width of the sublane model
    # correlation of a driver's lane-change eagerness with its car-following style (short T
    # and high a); see draw_lateral_drivers
    eagerness_correlation: float = 0.6
    # lcSpeedGain of a driver: base x exp(this x eagerness); 3 min, seed 2: 1 -> 2 raised the
    # changes per vehicle-hour 20.1 -> 25.8 and their rank correlation with eagerness 0.13 -> 0.16
    speed_gain_eagerness: float = 2.0
    # SL2015 parameters of a driver of eagerness 0; speed gain, assertiveness and cooperation
    # are scaled per driver. Keep-right and speed gain set the left:right mix and the rate
    # (2 min, seed 1, left share: lcKeepRight 3 / lcSpeedGain 1.5 / lcSpeedGainRight 1: 0.44;
    # 1 / 2 / 0.3: 0.53; 0.7 / 2.5 / 0.1: 0.64; 3 min, seed 2, changes per vehicle-hour in 8 s
    # windows: 0.7 / 2.5: 12.7, 1 / 4 (k = 1): 20.1, 1.5 / 8: 18.2 with mean speed 22.8 ->
    # 20.6 -> 14.3 m/s; real US-101 dev: left share 0.67 (I-80 0.75), 38 per vehicle-hour)
    sublane_lc_params: dict[str, float] = field(default_factory=lambda: {
        'lcStrategic': 1.0, 'lcCooperative': 1.0, 'lcSpeedGain': 4.0, 'lcSpeedGainRight': 0.1,
        'lcKeepRight': 1.0, 'lcOvertakeRight': 0.0, 'lcAssertive': 1.0})
    # per-driver lateral motion, lognormal around these medians; measured against the US-101
    # dev sets with tools/lateral_stats.py (lcSublane must stay 1: lower values leave cars
    # straddling the marking after a change, SUMO 1.28)
    max_speed_lat_median_mps: float = 1.6  # maxSpeedLat
    max_speed_lat_log_sd: float = 0.25
    accel_lat_median_mps2: float = 0.6  # lcAccelLat: sets the duration of most changes
    accel_lat_log_sd: float = 0.3
    # lcSigma, SL2015's lateral imperfection; 0: measured, 2 min, seed 1, a median of 0.5
    # gives in-lane wander but blocks the merge (mean speed 20.4 -> 12.1 m/s, merges 23 -> 13)
    lc_sigma_median: float = 0.0
    lc_sigma_log_sd: float = 0.5
    # in-lane wander added to the recorded d instead (sumo_sim.add_lane_wander): per driver a
    # smooth random offset of sd ~ lognormal(median, log sd) and time scale tau
    wander_sd_median_m: float = 0.2
    wander_sd_log_sd: float = 0.5
    wander_tau_median_s: float = 2.0
    wander_tau_log_sd: float = 0.3

    @property
    def observed_start_x(self) -> float:
        """Return the x of the start of the observed area, m."""
        return self.warmup_m

    @property
    def total_m(self) -> float:
        """Return the length of the mainline, m."""
        return self.warmup_m + self.observed_m + self.exit_m


@dataclass
class ScenarioFiles:
    """Paths of a generated scenario and the drawn ground truth."""

    folder: Path
    net: Path
    routes: Path
    sumocfg: Path
    ground_truth: dict[str, np.ndarray]


def find_sumo_binary(name: str) -> str:
    """
    Return the path of a SUMO binary (from the ``sumo`` wheel, SUMO_HOME or PATH).

    :param name: binary name, e.g. ``'netconvert'``
    :return: an executable path
    """
    candidates = []
    try:
        import sumo
        candidates.append(Path(sumo.SUMO_HOME) / 'bin' / name)
    except ImportError:
        pass
    if os.environ.get('SUMO_HOME'):
        candidates.append(Path(os.environ['SUMO_HOME']) / 'bin' / name)
    for candidate in candidates:
        if candidate.is_file():
            return str(candidate)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f'SUMO binary {name!r} not found')
    return found


def lane_flow_vph(config: ScenarioConfig, t_s: np.ndarray) -> np.ndarray:
    """Return the mainline demand per lane at times ``t_s`` (raised cosine, veh/h)."""
    phase = 2.0 * math.pi * np.asarray(t_s, dtype=np.float64) / (config.demand_period_min * 60.0)
    return (config.lane_flow_low_vph + (config.lane_flow_high_vph - config.lane_flow_low_vph)
            * 0.5 * (1.0 + np.cos(phase)))


def _poisson_departures(rng: np.random.Generator, rate_vph, horizon_s: float) -> np.ndarray:
    """Draw departure times of a non-homogeneous Poisson process by thinning."""
    t_grid = np.linspace(0.0, horizon_s, 256)
    peak = float(np.max(rate_vph(t_grid))) / 3600.0
    n = rng.poisson(peak * horizon_s)
    t = np.sort(rng.uniform(0.0, horizon_s, n))
    keep = rng.uniform(0.0, 1.0, n) < rate_vph(t) / 3600.0 / peak
    return t[keep]


def draw_drivers(rng: np.random.Generator, n: int, truck_share: float) -> dict[str, np.ndarray]:
    """
    Draw per-driver IDM parameters and vehicle sizes.

    Cars: T ~ lognormal(median 1.2 s), a ~ lognormal(median 1.2 m/s^2), delta ~ U(2, 6),
    b ~ U(1.5, 3) m/s^2, s0 ~ U(1, 3.5) m, v0 ~ N(31, 3) m/s, length ~ N(4.6, 0.5) m.
    Trucks: longer (10-20 m), wider, slower (v0 ~ N(25, 1.5) m/s) and gentler (a, b lower).

    :param rng: the seeded generator
    :param n: number of drivers
    :param truck_share: probability of a truck
    :return: columns of ``GROUND_TRUTH_COLUMNS`` except ``vehicle_id``, plus ``width_m``
    """
    truck = rng.uniform(0.0, 1.0, n) < truck_share
    t_s = np.clip(rng.lognormal(math.log(1.2), 0.3, n), 0.6, 2.5)
    a = np.clip(rng.lognormal(math.log(1.2), 0.3, n), 0.5, 2.5)
    delta = rng.uniform(2.0, 6.0, n)
    b = rng.uniform(1.5, 3.0, n)
    s0 = rng.uniform(1.0, 3.5, n)
    v0 = np.clip(rng.normal(31.0, 3.0, n), 22.0, 40.0)
    length = np.clip(rng.normal(4.6, 0.5, n), 3.5, 6.0)
    width = np.clip(rng.normal(1.85, 0.1, n), 1.6, 2.1)
    n_truck = int(truck.sum())
    t_s[truck] = np.clip(t_s[truck] * 1.3, 0.8, 3.0)
    a[truck] = np.clip(a[truck] * 0.6, 0.3, 1.2)
    b[truck] = np.clip(b[truck] * 0.8, 1.2, 2.5)
    v0[truck] = np.clip(rng.normal(25.0, 1.5, n_truck), 20.0, 29.0)
    length[truck] = rng.uniform(10.0, 20.0, n_truck)
    width[truck] = 2.5
    return {'T_s': t_s, 'a_mps2': a, 'delta': delta, 'b_mps2': b, 's0_m': s0, 'v0_mps': v0,
            'length_m': length, 'width_m': width,
            'vtype': np.where(truck, 'truck', 'car')}


def draw_lateral_drivers(rng: np.random.Generator, drivers: dict[str, np.ndarray],
                         config: ScenarioConfig) -> dict[str, np.ndarray]:
    """
    Draw per-driver lane-change eagerness and lateral behaviour for the sublane model.

    Car-following style is the standardised score of short time gap and strong acceleration,
    ``style = (ln(1.2 s / T) + ln(a / 1.2 m/s^2)) / (0.3 sqrt(2))`` (``draw_drivers`` draws T and
    a lognormal with sd 0.3 around 1.2), and the eagerness ``e = rho style + sqrt(1 - rho^2) z``
    with ``rho = config.eagerness_correlation``, z ~ N(0, 1): drivers who follow closely and
    accelerate hard also change lanes more eagerly and faster. From e (SL2015 parameters):
    lcSpeedGain x exp(k e) (k = ``config.speed_gain_eagerness``), lcAssertive x exp(0.25 e),
    lcCooperative x exp(-0.3 e) (at most 1), maxSpeedLat x exp(0.1 e) and lcAccelLat x
    exp(0.2 e), each of the last two also with its own lognormal spread; lcSigma and the
    in-lane wander (sd and time constant of the offset that ``sumo_sim.add_lane_wander`` adds)
    are lognormal and independent of e. These draws follow those of ``draw_drivers`` on the
    same generator, so a seed's car-following parameters are those of the lc2013 scenario.

    :param rng: the generator that drew ``drivers``
    :param drivers: columns from ``draw_drivers``
    :param config: the scenario (base parameters and spreads)
    :return: the columns of ``LATERAL_GROUND_TRUTH_COLUMNS``
    """
    n = drivers['T_s'].size
    rho = float(np.clip(config.eagerness_correlation, -1.0, 1.0))
    style = (np.log(1.2 / drivers['T_s']) + np.log(drivers['a_mps2'] / 1.2)) / (
        0.3 * math.sqrt(2.0))
    eagerness = rho * style + math.sqrt(1.0 - rho * rho) * rng.standard_normal(n)
    base = config.sublane_lc_params
    max_speed_lat = config.max_speed_lat_median_mps * np.exp(
        0.1 * eagerness + config.max_speed_lat_log_sd * rng.standard_normal(n))
    accel_lat = config.accel_lat_median_mps2 * np.exp(
        0.2 * eagerness + config.accel_lat_log_sd * rng.standard_normal(n))
    lc_sigma = config.lc_sigma_median * np.exp(config.lc_sigma_log_sd * rng.standard_normal(n))
    wander_sd = config.wander_sd_median_m * np.exp(
        config.wander_sd_log_sd * rng.standard_normal(n))
    wander_tau = config.wander_tau_median_s * np.exp(
        config.wander_tau_log_sd * rng.standard_normal(n))
    return {
        'eagerness': eagerness,
        'lc_speed_gain': np.clip(base['lcSpeedGain'] * np.exp(
            config.speed_gain_eagerness * eagerness), 0.01, 100.0),
        'lc_assertive': base['lcAssertive'] * np.exp(0.25 * eagerness),
        'lc_cooperative': np.minimum(base['lcCooperative'] * np.exp(-0.3 * eagerness), 1.0),
        'max_speed_lat_mps': np.clip(max_speed_lat, 0.5, 2.0),
        'accel_lat_mps2': np.clip(accel_lat, 0.2, 1.5),
        'lc_sigma': np.clip(lc_sigma, 0.0, 2.0),
        'wander_sd_m': np.clip(wander_sd, 0.0, 0.5),
        'wander_tau_s': np.clip(wander_tau, 0.5, 10.0),
    }


def _write_plain_network(config: ScenarioConfig, folder: Path) -> tuple[Path, Path, Path]:
    """Write the plain-XML nodes, edges and connections."""
    x0 = config.observed_start_x
    xs = {'n0': 0.0, 'n1': x0, 'n2': x0 + config.merge_start_m, 'n3': x0 + config.merge_end_m,
          'n4': x0 + config.observed_m, 'n5': config.total_m}
    ramp_dx = config.ramp_m * math.cos(math.radians(8.0))
    ramp_dy = config.ramp_m * math.sin(math.radians(8.0))
    y_edge = -config.n_lanes * config.lane_width_m  # right edge of the mainline
    nodes = folder / 'highway.nod.xml'
    lines = ['<nodes>']
    for name, x in xs.items():
        lines.append(f'    <node id="{name}" x="{x:.2f}" y="0.00" type="priority"/>')
    ramp_start = (xs['n2'] - ramp_dx, y_edge - ramp_dy)
    lines.append(f'    <node id="r0" x="{ramp_start[0]:.2f}" y="{ramp_start[1]:.2f}" '
                 'type="priority"/>')
    lines.append('</nodes>')
    nodes.write_text('\n'.join(lines) + '\n')

    n = config.n_lanes
    w = config.lane_width_m
    v = config.speed_limit_mps
    edges = folder / 'highway.edg.xml'
    spec = [('warmup', 'n0', 'n1', n), ('observed_up', 'n1', 'n2', n),
            ('merge', 'n2', 'n3', n + 1), ('observed_down', 'n3', 'n4', n),
            ('exit', 'n4', 'n5', min(config.exit_lanes, n))]
    lines = ['<edges>']
    for name, a, b, lanes in spec:
        speed = config.exit_speed_mps if name == 'exit' else v
        lines.append(f'    <edge id="{name}" from="{a}" to="{b}" numLanes="{lanes}" '
                     f'speed="{speed:.2f}" width="{w:.2f}" priority="2" spreadType="right"/>')
    # the ramp's left border ends on the mainline's right border, so it continues lane 7
    shape = f'{ramp_start[0]:.2f},{ramp_start[1]:.2f} {xs["n2"]:.2f},{y_edge:.2f}'
    lines.append(f'    <edge id="{RAMP_EDGE}" from="r0" to="n2" numLanes="1" speed="{v:.2f}" '
                 f'width="{w:.2f}" priority="1" spreadType="right" shape="{shape}"/>')
    lines.append('</edges>')
    edges.write_text('\n'.join(lines) + '\n')

    connections = folder / 'highway.con.xml'
    lines = ['<connections>']
    for k in range(n):
        lines.append(f'    <connection from="observed_up" to="merge" fromLane="{k}" '
                     f'toLane="{k + 1}"/>')
        lines.append(f'    <connection from="merge" to="observed_down" fromLane="{k + 1}" '
                     f'toLane="{k}"/>')
    lines.append(f'    <connection from="{RAMP_EDGE}" to="merge" fromLane="0" toLane="0"/>')
    lines.append('</connections>')
    connections.write_text('\n'.join(lines) + '\n')
    return nodes, edges, connections


def write_network(config: ScenarioConfig, folder: Path) -> Path:
    """
    Write the plain network files and convert them with netconvert.

    :param config: the scenario
    :param folder: work folder (created if needed)
    :return: path of ``highway.net.xml``
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    nodes, edges, connections = _write_plain_network(config, folder)
    net = folder / 'highway.net.xml'
    cmd = [find_sumo_binary('netconvert'), '--node-files', str(nodes), '--edge-files', str(edges),
           '--connection-files', str(connections), '--output-file', str(net),
           '--no-turnarounds', 'true', '--offset.disable-normalization', 'true',
           '--junctions.corner-detail', '0', '--no-internal-links', 'false',
           '--default.lanewidth', f'{config.lane_width_m:.2f}', '--no-warnings', 'true']
    result = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if result.returncode != 0 or not net.is_file():
        raise RuntimeError(f'netconvert failed: {result.stderr.strip()}')
    return net


def _vtype_xml(index: int, drivers: dict[str, np.ndarray], config: ScenarioConfig) -> str:
    """Return the vType element of one driver."""
    if config.lateral_model == 'sublane':
        params = dict(config.sublane_lc_params)
        params.update(lcSpeedGain=drivers['lc_speed_gain'][index],
                      lcAssertive=drivers['lc_assertive'][index],
                      lcCooperative=drivers['lc_cooperative'][index],
                      lcAccelLat=drivers['accel_lat_mps2'][index],
                      lcSigma=drivers['lc_sigma'][index])
        model = 'SL2015'  # SUMO 1.28 refuses LC2013 in a sublane simulation
        extra = (f'maxSpeedLat="{drivers["max_speed_lat_mps"][index]:.4f}" '
                 'latAlignment="center" ')
    else:
        params, model, extra = config.lc_params, 'LC2013', ''
    lc = ' '.join(f'{k}="{v:.4g}"' for k, v in sorted(params.items()))
    vclass = 'truck' if drivers['vtype'][index] == 'truck' else 'passenger'
    return (f'    <vType id="d{index}" vClass="{vclass}" carFollowModel="IDM" '
            f'laneChangeModel="{model}" {extra}tau="{drivers["T_s"][index]:.4f}" '
            f'accel="{drivers["a_mps2"][index]:.4f}" delta="{drivers["delta"][index]:.4f}" '
            f'decel="{drivers["b_mps2"][index]:.4f}" emergencyDecel="9.0" '
            f'minGap="{drivers["s0_m"][index]:.4f}" maxSpeed="{drivers["v0_mps"][index]:.4f}" '
            f'desiredMaxSpeed="{drivers["v0_mps"][index]:.4f}" speedFactor="1" speedDev="0" '
            f'length="{drivers["length_m"][index]:.4f}" width="{drivers["width_m"][index]:.4f}" '
            f'sigma="0" {lc}/>')


def write_routes(config: ScenarioConfig, folder: Path) -> tuple[Path, dict[str, np.ndarray]]:
    """
    Draw the demand and the drivers and write the route file.

    Vehicle ids are 1, 2, ... in departure order; driver ``i`` has vType ``d<i>``.

    :param config: the scenario (its ``seed`` seeds the numpy Generator)
    :param folder: work folder
    :return: the route file and the ground-truth columns (``GROUND_TRUTH_COLUMNS`` + width)
    """
    rng = np.random.default_rng(config.seed)
    horizon = config.minutes * 60.0
    main = _poisson_departures(
        rng, lambda t: lane_flow_vph(config, t) * config.n_lanes, horizon)
    ramp = _poisson_departures(
        rng, lambda t: lane_flow_vph(config, t) * config.n_lanes * config.ramp_share, horizon)
    weights = np.asarray(config.depart_lane_weights[:config.n_lanes], dtype=np.float64)
    lanes = rng.choice(config.n_lanes, size=main.size, p=weights / weights.sum())
    t_all = np.concatenate([main, ramp])
    is_ramp = np.concatenate([np.zeros(main.size, bool), np.ones(ramp.size, bool)])
    lane_all = np.concatenate([lanes, np.zeros(ramp.size, np.int64)])
    order = np.lexsort((is_ramp, t_all))
    t_all, is_ramp, lane_all = t_all[order], is_ramp[order], lane_all[order]
    # SUMO departs with 0.1 s resolution; round here so that the file states what happens
    t_all = np.round(t_all / FRAME_PERIOD_S) * FRAME_PERIOD_S
    drivers = draw_drivers(rng, t_all.size, config.truck_share)
    if config.lateral_model == 'sublane':
        drivers.update(draw_lateral_drivers(rng, drivers, config))
    drivers['vehicle_id'] = np.arange(1, t_all.size + 1, dtype=np.int64)

    main_route = ' '.join(MAINLINE_EDGES)
    ramp_route = ' '.join((RAMP_EDGE,) + MAINLINE_EDGES[2:])
    lines = ['<routes>']
    lines.extend(_vtype_xml(i, drivers, config) for i in range(t_all.size))
    lines.append(f'    <route id="main" edges={quoteattr(main_route)}/>')
    lines.append(f'    <route id="onramp" edges={quoteattr(ramp_route)}/>')
    for i in range(t_all.size):
        route = 'onramp' if is_ramp[i] else 'main'
        lines.append(f'    <vehicle id="{drivers["vehicle_id"][i]}" type="d{i}" route="{route}" '
                     f'depart="{t_all[i]:.1f}" departLane="{lane_all[i]}" departPos="base" '
                     f'departSpeed="max"/>')
    lines.append('</routes>')
    routes = Path(folder) / 'highway.rou.xml'
    routes.write_text('\n'.join(lines) + '\n')
    drivers['ramp'] = is_ramp
    return routes, drivers


def write_sumocfg(config: ScenarioConfig, folder: Path, net: Path, routes: Path) -> Path:
    """Write the SUMO configuration (0.1 s steps, seed, lane-change duration)."""
    end = config.minutes * 60.0 + 120.0  # let the last departures pass the observed area
    if config.lateral_model == 'sublane':
        lateral = f'<lateral-resolution value="{config.lateral_resolution_m:.3f}"/>'
    elif config.lateral_model == 'lc2013':
        lateral = f'<lanechange.duration value="{config.lane_change_duration_s:.2f}"/>'
    else:
        raise ValueError(f'lateral_model must be lc2013 or sublane, not {config.lateral_model!r}')
    text = f"""<configuration>
    <input>
        <net-file value="{net.name}"/>
        <route-files value="{routes.name}"/>
    </input>
    <time>
        <begin value="0"/>
        <end value="{end:.1f}"/>
        <step-length value="{FRAME_PERIOD_S}"/>
    </time>
    <processing>
        {lateral}
        <time-to-teleport value="-1"/>
        <default.speeddev value="0"/>
    </processing>
    <random_number>
        <seed value="{config.seed}"/>
    </random_number>
    <report>
        <no-step-log value="true"/>
        <no-warnings value="true"/>
        <duration-log.disable value="true"/>
    </report>
</configuration>
"""
    path = Path(folder) / 'highway.sumocfg'
    path.write_text(text)
    return path


def build_scenario(config: ScenarioConfig, folder: Path) -> ScenarioFiles:
    """Write network, routes and configuration of ``config`` into ``folder``."""
    folder = Path(folder)
    net = write_network(config, folder)
    routes, drivers = write_routes(config, folder)
    cfg = write_sumocfg(config, folder, net, routes)
    (folder / 'scenario.json').write_text(json.dumps(asdict(config), indent=2) + '\n')
    return ScenarioFiles(folder=folder, net=net, routes=routes, sumocfg=cfg, ground_truth=drivers)


def write_ground_truth_csv(ground_truth: dict[str, np.ndarray], path: Path,
                           vehicle_ids: np.ndarray | None = None) -> Path:
    """
    Write one row per vehicle with its drawn IDM parameters (``GROUND_TRUTH_COLUMNS``).

    Drivers of the sublane scenario also carry ``LATERAL_GROUND_TRUTH_COLUMNS``, appended.

    :param ground_truth: columns from ``write_routes``
    :param path: output CSV
    :param vehicle_ids: if given, only these vehicles (e.g. those that were recorded)
    :return: ``path``
    """
    ids = ground_truth['vehicle_id']
    keep = np.ones(ids.size, bool) if vehicle_ids is None else np.isin(ids, vehicle_ids)
    lateral = tuple(c for c in LATERAL_GROUND_TRUTH_COLUMNS if c in ground_truth)
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow(GROUND_TRUTH_COLUMNS + lateral)
        for i in np.flatnonzero(keep):
            writer.writerow([int(ids[i])] + [
                f'{ground_truth[c][i]:.4f}' for c in GROUND_TRUTH_COLUMNS[1:-1]]
                + [str(ground_truth['vtype'][i])]
                + [f'{ground_truth[c][i]:.4f}' for c in lateral])
    return Path(path)
