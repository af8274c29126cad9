"""A scenario's ``communication``, ``actuation``, ``disturbance`` and ``controller.inertia``, checked and
built into a :class:`lcons.plant.Loop` (None when the scenario has none of them: the ideal loop).

Every bad value is one ``FILE:LINE: key: message`` (a :class:`ScenarioError` from ``source.error``).
"""

from __future__ import annotations

import math

import numpy as np

from ..graphs import CommunicationGraph
from ..groups.base import MatrixLieGroup
from ..mechanics import Agents
from ..plant import Actuation, Communication, ConstantDisturbance, Loop, Noise, RandomDisturbance, Saturation, SinusoidDisturbance
from .schema import Scenario
from .source import Source


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _seconds(source: Source, loc: tuple, value) -> float:
    if not _number(value) or not math.isfinite(value) or value < 0:
        raise source.error(loc, f"a delay is a finite number of seconds >= 0, got {value!r}")
    return float(value)


def _seed_of(source: Source, loc: tuple, value) -> list[int]:
    seeds = value if isinstance(value, list) else [value]
    if not seeds or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in seeds):
        raise source.error(loc, f"a seed is an integer >= 0 or a list of them, got {value!r}")
    return [int(x) for x in seeds]


def _delays(s: Scenario, source: Source, graph: CommunicationGraph, n: int) -> np.ndarray:
    """Per edge of ``graph`` (s): one number, ``{uniform: [lo, hi], seed}`` or ``{links: [...], others}``;
    an undirected link has one delay both ways."""
    spec = s.communication.delay.seconds
    loc = ("communication", "delay", "seconds")
    E = graph.n_edges
    if not isinstance(spec, dict):
        return np.full(E, _seconds(source, loc, spec))
    forms = [k for k in ("uniform", "links") if k in spec]
    allowed = {"uniform": {"uniform", "seed"}, "links": {"links", "others"}}
    if len(forms) != 1:
        raise source.error(loc, "give a number, {uniform: [lo, hi], seed} or {links: [[a, b, seconds], ...], others}")
    unknown = sorted(set(spec) - allowed[forms[0]])
    if unknown:
        raise source.error(loc + (unknown[0],), f"{unknown[0]} is not a key of {forms[0]} delays "
                                                f"(keys: {', '.join(sorted(allowed[forms[0]]))})")
    r, snd = graph.receiver, graph.sender
    # a link's key: the arc (sender, receiver) when directed, the unordered pair otherwise
    keys = list(zip(snd.tolist(), r.tolist())) if graph.directed else [tuple(sorted(p)) for p in zip(snd.tolist(), r.tolist())]
    if forms[0] == "uniform":
        bounds = spec["uniform"]
        if not (isinstance(bounds, list) and len(bounds) == 2):
            raise source.error(loc + ("uniform",), f"uniform is [lo, hi] in seconds, got {bounds!r}")
        lo, hi = (_seconds(source, loc + ("uniform", k), x) for k, x in enumerate(bounds))
        if hi < lo:
            raise source.error(loc + ("uniform",), f"[lo, hi] with lo <= hi, got [{lo:g}, {hi:g}]")
        if "seed" not in spec:
            raise source.error(loc, "uniform delays need a seed")
        links = sorted(set(keys))
        drawn = np.random.default_rng(_seed_of(source, loc + ("seed",), spec["seed"])).uniform(lo, hi, len(links))
        table = dict(zip(links, drawn))
        return np.array([table[k] for k in keys])
    from .build import _node  # noqa: PLC0415 - the one reader of agent numbers

    entries = spec["links"]
    if not isinstance(entries, list) or not entries:
        raise source.error(loc + ("links",), "links is a non-empty list of [a, b, seconds]")
    out = np.full(E, _seconds(source, loc + ("others",), spec.get("others", 0.0)))
    given: dict[tuple, float] = {}
    for i, entry in enumerate(entries):
        where = loc + ("links", i)
        if not (isinstance(entry, list) and len(entry) == 3):
            raise source.error(where, f"each link is [a, b, seconds], got {entry!r}")
        if any(isinstance(x, bool | float) for x in entry[:2]):
            raise source.error(where, "a link's ends are agent numbers (or r)")
        a = _node(source, where + (0,), entry[0], n, s.objective == 3)
        b = _node(source, where + (1,), entry[1], n, s.objective == 3)
        tau = _seconds(source, where + (2,), entry[2])
        key = (a, b) if graph.directed else tuple(sorted((a, b)))
        if key in given and given[key] != tau:
            raise source.error(where, f"[{entry[0]}, {entry[1]}] is given twice, with {given[key]:g} s and {tau:g} s")
        hit = np.array([k == key for k in keys])
        if not np.any(hit):
            raise source.error(where, f"[{entry[0]}, {entry[1]}] is not a link of the graph")
        given[key] = tau
        out[hit] = tau
    return out


def _communication(s: Scenario, source: Source, G: MatrixLieGroup, graph: CommunicationGraph, n: int,
                   dt: float | None, t_final: float, warnings: list[str]) -> Communication | None:
    c = s.communication
    if c is None:
        return None
    delays = np.zeros(graph.n_edges)
    model = "relative"
    if c.delay is not None:
        delays, model = _delays(s, source, graph, n), c.delay.model
        positive = delays[delays > 0]
        if dt is not None and positive.size and c.sample_period_s is None and np.min(positive) < dt * (1 - 1e-9):
            raise source.error(("communication", "delay", "seconds"),
                               f"the shortest delay ({np.min(positive):g} s) is below integrator.dt ({dt:g} s): the method "
                               "of steps takes no step longer than a delay (lower dt, or use an adaptive run)")
        if positive.size and np.max(positive) >= t_final:
            warnings.append(f"the longest delay ({np.max(positive):g} s) is not shorter than the run ({t_final:g} s): "
                            "no delayed information arrives")
    T = c.sample_period_s
    if T is not None and dt is not None and T < dt * (1 - 1e-9):
        raise source.error(("communication", "sample_period_s"),
                           f"sample period {T:g} s is below integrator.dt ({dt:g} s): steps land on every sample")
    if c.jitter_s and T is None:
        raise source.error(("communication", "jitter_s"), "jitter is of sample instants: give sample_period_s")
    if T is not None and c.jitter_s >= T:
        raise source.error(("communication", "jitter_s"), f"jitter ({c.jitter_s:g} s) must be below the sample period ({T:g} s)")
    if T is not None and t_final / T > 1e7:
        raise source.error(("communication", "sample_period_s"), f"{t_final / T:.3g} samples over the run; at most 1e7")
    noise = None
    if c.noise is not None:
        if T is None:
            raise source.error(("communication", "noise"),
                               "measurement noise is drawn at samples: give communication.sample_period_s")
        noise = _noise(s, source, G)
        if not (np.any(noise.element_std) or np.any(noise.velocity_std)):
            noise = None  # zero noise: the sampled run without it, bit for bit
    return Communication(model=model, delays=delays, sample_period=T, jitter=c.jitter_s,
                         jitter_seed=_seed_of(source, ("communication", "jitter_seed"), c.jitter_seed), noise=noise)


def _noise(s: Scenario, source: Source, G: MatrixLieGroup) -> Noise:
    spec = s.communication.noise
    angular = G.parts.angular_components(G.dim)
    element, velocity = np.zeros(G.dim), np.zeros(G.dim)
    deg = math.pi / 180
    for key, mask, target, scale in (("attitude_deg", angular, element, deg), ("rate_deg_s", angular, velocity, deg),
                                     ("position_m", ~angular, element, 1.0), ("velocity_m_s", ~angular, velocity, 1.0)):
        value = getattr(spec, key)
        if value and not np.any(mask):
            kind = "rotation" if key in ("attitude_deg", "rate_deg_s") else "translation"
            raise source.error(("communication", "noise", key), f"{G.name} has no {kind} components")
        target[mask] = value * scale
    return Noise(element_std=element, velocity_std=velocity, seed=_seed_of(source, ("communication", "noise", "seed"), spec.seed))


def _block(source: Source, loc: tuple, value, n: int, k: int, what: str) -> np.ndarray:
    """``(n, k)`` from one number, ``k`` numbers (every agent) or ``n`` lists of ``k``."""
    flat = value if isinstance(value, list) else [value]
    flat = [y for x in flat for y in (x if isinstance(x, list) else [x])]
    if any(isinstance(x, bool) or not _number(x) for x in flat):
        raise source.error(loc, f"{what} must be numbers")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise source.error(loc, f"{what} must be numbers") from None
    if arr.ndim == 0 or arr.shape == (k,):
        arr = np.broadcast_to(arr, (n, k))
    elif arr.shape != (n, k):
        raise source.error(loc, f"{what} needs one number, {k} (one per component) or {n} lists of {k} (one per agent)")
    if not np.all(np.isfinite(arr)):
        raise source.error(loc, f"{what} must be finite")
    return np.ascontiguousarray(arr, dtype=float)


def _disturbances(s: Scenario, source: Source, G: MatrixLieGroup, n: int, t0: float, t_final: float) -> tuple:
    d = s.disturbance
    if d is None:
        return ()
    angular = G.parts.angular_components(G.dim)
    out = []
    for key, mask in (("torque", angular), ("force", ~angular)):
        spec = getattr(d, key)
        if spec is None:
            continue
        loc = ("disturbance", key)
        if not np.any(mask):
            raise source.error(loc, f"{G.name} has no {'angular' if key == 'torque' else 'linear'} input components")
        given = [name for name in ("constant", "sinusoid", "random") if getattr(spec, name) is not None]
        if len(given) != 1:
            raise source.error(loc, "give one of constant, sinusoid, random")
        k = int(np.sum(mask))
        kind = given[0]
        if kind == "constant":
            process = ConstantDisturbance(_block(source, loc + ("constant",), spec.constant, n, k, "constant"))
        elif kind == "sinusoid":
            sn = spec.sinusoid
            amplitude, frequency, phase = (_block(source, loc + ("sinusoid", key), getattr(sn, key), n, k, key)
                                           for key in ("amplitude", "frequency_hz", "phase_deg"))
            process = SinusoidDisturbance(amplitude, frequency, np.deg2rad(phase))
        else:
            rn = spec.random
            std = _block(source, loc + ("random", "std"), rn.std, 1, k, "std")[0]
            hold = rn.hold_s if rn.hold_s is not None else rn.correlation_s / 10
            if (t_final - t0) / hold > 1e6:
                raise source.error(loc + ("random", "hold_s"), f"{(t_final - t0) / hold:.3g} jumps over the run; at most 1e6")
            seed = _seed_of(source, loc + ("random", "seed"), rn.seed)
            process = RandomDisturbance(std, rn.correlation_s, hold, seed, n, t0, t_final)
        out.append((mask, process))
    return tuple(out)


def _saturation(s: Scenario, source: Source, G: MatrixLieGroup) -> Saturation | None:
    spec = None if s.actuation is None else s.actuation.saturation
    if spec is None:
        return None
    loc = ("actuation", "saturation")
    angular = G.parts.angular_components(G.dim)
    if spec.torque is None and spec.force is None:
        raise source.error(loc, "give a torque bound (N m), a force bound (N), or both")
    if spec.torque is not None and not np.any(angular):
        raise source.error(loc + ("torque",), f"{G.name}'s inputs have no torque components: bound them with force")
    if spec.force is not None and np.all(angular):
        raise source.error(loc + ("force",), f"{G.name}'s inputs are torques only: bound them with torque")
    return Saturation(angular, torque=math.inf if spec.torque is None else spec.torque,
                      force=math.inf if spec.force is None else spec.force, mode=spec.mode)


def build_loop(s: Scenario, source: Source, G: MatrixLieGroup, graph: CommunicationGraph, plant: Agents,
               believed: Agents, law, dt: float | None, t0: float, t_final: float, warnings: list[str]) -> Loop | None:
    """The scenario's loop around ``law`` (built with the ``believed`` agents), or None if it is ideal."""
    n = plant.n
    communication = _communication(s, source, G, graph, n, dt, t_final, warnings)
    actuation = Actuation(_saturation(s, source, G), _disturbances(s, source, G, n, t0, t_final))
    loop = Loop(law, plant, communication, actuation)
    ideal = loop.communication is None and actuation.saturation is None and not actuation.disturbances
    return None if ideal and believed is plant else loop
