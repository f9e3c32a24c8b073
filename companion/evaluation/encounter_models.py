"""Intruder tracks sampled from the MIT Lincoln Laboratory encounter models, and encounters built on them.

Theory of operation
-------------------
An encounter-model parameter file (``em-model-manned-bayes``, see ``/work/shared/encounter-models``
wherever ``--models-dir`` / ``COMPANION_ENCOUNTER_MODELS`` points) describes how ONE aircraft flies,
as two discrete Bayesian networks over binned variables: an *initial* network (altitude layer,
airspeed, acceleration, vertical rate, turn rate, and for the uncorrelated models a geographic
domain and an airspace class) and a *transition* network that redraws the three rates every
second from the state the second before. :func:`read_model` parses a file; each variable's
counts become, per parent configuration, a categorical distribution over its bins with a
Dirichlet prior of one per cell added (as the reference sampler does). :func:`sample_initial`
draws the initial network's bins in topological order and :func:`sample_tracks` runs the
transition network at 1 Hz, turns bins into values uniformly within their edges (a bin that
straddles zero gives exactly zero; a value is redrawn inside its bin with the file's resample
rate while the bin holds) and integrates speed, heading and altitude into a track at 1 s, in
metres (north, east, altitude), starting at the origin on heading north. Tracks whose speed
leaves the model's speed range are rejected, as the reference does.

:func:`generate_model` makes an encounter set from a model: the ownship and its route as the
straight-line generator makes them (:mod:`companion.evaluation.encounters`), a time of closest
approach ``t_c``, a horizontal miss (0 to 2 r1, across the relative velocity) and a vertical one
(0 to 100 m), and a sampled intruder track rotated at random and translated so that at ``t_c``
it is at that offset from where the unperturbed route puts the ownship. The track keeps its own
climbs and descents, relative to its altitude at ``t_c`` (so the models' altitude layers only
shape the dynamics: the lowest one is sampled, where drones fly), kept at least 10 m above the
ground. The track is thinned to a point every few seconds (and at ``t_c``). Everything comes from
one seeded numpy generator; numpy only.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.evaluation import encounters as straight

#: ``--model`` names and their parameter files.
MODEL_FILES = {
    "ga": "uncor_1200only_fwse_v1p2.txt",
    "ga_adsb": "uncor_1200exclude_fwse_v1p2.txt",
    "rotorcraft": "uncor_1200only_rotorcraft_v1p2.txt",
    "glider": "glider_v1.txt",
    "paraglider": "paraglider_v1.txt",
}
MODELS = ("straight",) + tuple(MODEL_FILES)
ENV_VAR = "COMPANION_ENCOUNTER_MODELS"
PRIOR = 1.0  # Dirichlet prior per cell, as the reference sampler's

KT_TO_M_S = 1852.0 / 3600.0
FT_TO_M = 0.3048
MIN_ALT_M = 10.0
THIN_S = 3  # a kept track point every THIN_S seconds


class ModelError(ValueError):
    """A parameter file that cannot be read, or a models directory that is missing."""


@dataclass(frozen=True)
class Network:
    """A discrete Bayesian network: ``graph[i, j]`` is an edge from parent i to child j; ``tables[i]``
    is ``(r_i, q_i)`` counts (None for a variable the network does not draw)."""

    labels: tuple[str, ...]
    graph: np.ndarray
    bins: np.ndarray
    tables: tuple[np.ndarray | None, ...]

    def parents(self, i: int) -> np.ndarray:
        return np.flatnonzero(self.graph[:, i])

    def order(self) -> list[int]:
        """The variables in a topological order (parents first)."""
        n = len(self.labels)
        indegree = self.graph.sum(axis=0).astype(int)
        ready = [i for i in range(n) if indegree[i] == 0]
        out = []
        while ready:
            i = ready.pop(0)
            out.append(i)
            for j in np.flatnonzero(self.graph[i]):
                indegree[j] -= 1
                if indegree[j] == 0:
                    ready.append(int(j))
        if len(out) != n:
            raise ModelError("the network's graph has a cycle")
        return out

    def column(self, i: int, states: np.ndarray) -> np.ndarray:
        """The column of each row of ``states`` (``(M, n)`` 0-based bins) in variable i's table: the
        first parent's bin varies fastest."""
        index = np.zeros(states.shape[0], dtype=np.int64)
        stride = 1
        for p in self.parents(i):
            index += states[:, p] * stride
            stride *= int(self.bins[p])
        return index

    def cdf(self, i: int, prior: float = PRIOR) -> np.ndarray:
        table = self.tables[i]
        assert table is not None
        weights = table + prior
        return np.cumsum(weights, axis=0) / weights.sum(axis=0)

    def draw(self, rng: np.random.Generator, i: int, states: np.ndarray, cdf: np.ndarray) -> np.ndarray:
        """Variable i's bin for each row of ``states`` (its parents already drawn)."""
        columns = cdf[:, self.column(i, states)]  # (r_i, M)
        u = rng.random(states.shape[0])
        return np.minimum((columns < u).sum(axis=0), int(self.bins[i]) - 1)


@dataclass(frozen=True)
class Model:
    """One parameter file: the two networks, the bin edges (None: categorical) and the resample rates."""

    name: str
    initial: Network
    transition: Network
    edges: tuple[np.ndarray | None, ...]
    resample_rates: np.ndarray
    #: (variable at t, variable at t+1) in the transition network, e.g. ``\\dot v(t)``, ``\\dot v(t+1)``
    temporal: tuple[tuple[int, int], ...]

    def index(self, label: str) -> int:
        return self.initial.labels.index(label)


def _sections(text: str, source: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    name = None
    for line in text.splitlines():
        if line.startswith("#"):
            name = line[1:].strip()
            out[name] = []
        elif name is not None and line.strip():
            out[name].append(line.strip())
    return out


def _labels(lines: list[str]) -> tuple[str, ...]:
    return tuple(part.strip().strip('"') for part in " ".join(lines).split(",") if part.strip())


def _numbers(lines: list[str]) -> np.ndarray:
    return np.array([float(x) for line in lines for x in line.split()])


def _network(sections, suffix: str, source: str, drawn: range) -> Network:
    try:
        labels = _labels(sections[f"labels_{suffix}"])
        graph = np.array([[float(x) for x in line.split()] for line in sections[f"G_{suffix}"]]) != 0
        bins = _numbers(sections[f"r_{suffix}"]).astype(int)
        counts = _numbers(sections[f"N_{suffix}"])
    except KeyError as exc:
        raise ModelError(f"{source}: no section '# {exc.args[0]}'") from None
    n = len(labels)
    if graph.shape != (n, n) or bins.shape != (n,):
        raise ModelError(f"{source}: G_{suffix} / r_{suffix} do not match the {n} labels")
    tables: list[np.ndarray | None] = [None] * n
    at = 0
    for i in drawn:
        r, q = int(bins[i]), int(np.prod(bins[graph[:, i]]))
        if at + r * q > counts.size:
            raise ModelError(f"{source}: N_{suffix} is too short for variable {labels[i]}")
        tables[i] = counts[at:at + r * q].reshape(q, r).T  # column-major: the variable's bin fastest
        at += r * q
    if at != counts.size:
        raise ModelError(f"{source}: N_{suffix} holds {counts.size} counts, the networks need {at}")
    return Network(labels, graph, bins, tuple(tables))


def parse_model(text: str, name: str = "model", source: str = "<text>") -> Model:
    """A parameter file's text as a :class:`Model`."""
    sections = _sections(text, source)
    n0 = len(_labels(sections.get("labels_initial", [])))
    initial = _network(sections, "initial", source, range(n0))
    n1 = len(_labels(sections.get("labels_transition", [])))
    transition = _network(sections, "transition", source, range(n0, n1))
    edges = []
    for line in sections.get("boundaries", []):
        edges.append(None if line.strip() == "*" else np.array([float(x) for x in line.split()]))
    if len(edges) != n0:
        raise ModelError(f"{source}: {len(edges)} boundary lines for {n0} variables")
    for i, e in enumerate(edges):
        if e is not None and (e.size != initial.bins[i] + 1 or np.any(np.diff(e) <= 0)):
            raise ModelError(f"{source}: boundaries of {initial.labels[i]} do not match its {initial.bins[i]} bins")
    rates = _numbers(sections.get("resample_rates", []))
    if rates.shape != (n0,):
        raise ModelError(f"{source}: resample_rates must hold {n0} values")
    labels = transition.labels
    temporal = []
    for i, label in enumerate(labels):
        if label.endswith("(t)"):
            temporal.append((i, labels.index(label[:-3] + "(t+1)")))
    if tuple(lab.removesuffix("(t)") for lab in labels[:n0]) != initial.labels:
        raise ModelError(f"{source}: the transition network's first variables are not the initial ones")
    return Model(name, initial, transition, tuple(edges), rates, tuple(temporal))


def models_dir(path: str | os.PathLike | None = None) -> Path:
    """The directory holding the parameter files: ``path``, else $COMPANION_ENCOUNTER_MODELS; a clear
    error when neither is given or it is missing (the files are not shipped: license and size)."""
    chosen = path or os.environ.get(ENV_VAR)
    if not chosen:
        raise ModelError(f"no encounter-model directory: give --models-dir DIR or set {ENV_VAR} to a copy of "
                         f"the model/ folder of Airspace-Encounter-Models/em-model-manned-bayes")
    where = Path(chosen)
    if not where.is_dir():
        raise ModelError(f"encounter-model directory {where} not found: give --models-dir DIR or set {ENV_VAR} "
                         f"to a copy of the model/ folder of Airspace-Encounter-Models/em-model-manned-bayes")
    return where


def read_model(name: str, directory: str | os.PathLike | None = None) -> Model:
    """The model ``name`` (a key of :data:`MODEL_FILES`) read from the models directory."""
    if name not in MODEL_FILES:
        raise ModelError(f"unknown encounter model {name!r}: one of {', '.join(MODELS)}")
    path = models_dir(directory) / MODEL_FILES[name]
    if not path.is_file():
        raise ModelError(f"{path}: no such parameter file (--models-dir or {ENV_VAR})")
    return parse_model(path.read_text(), name, str(path))


# --- sampling ----------------------------------------------------------------------------------

def sample_initial(model: Model, rng: np.random.Generator, m: int, prior: float = PRIOR) -> np.ndarray:
    """``(m, n_initial)`` 0-based bins drawn from the initial network."""
    net = model.initial
    states = np.zeros((m, len(net.labels)), dtype=np.int64)
    for i in net.order():
        states[:, i] = net.draw(rng, i, states, net.cdf(i, prior))
    return states


def transition_step(model: Model, rng: np.random.Generator, states: np.ndarray, cdfs=None) -> np.ndarray:
    """The initial-variable bins one second later: the dynamic variables redrawn by the transition
    network from ``states`` (``(M, n_initial)``), the others unchanged."""
    net = model.transition
    n0 = len(model.initial.labels)
    x = np.zeros((states.shape[0], len(net.labels)), dtype=np.int64)
    x[:, :n0] = states
    drawn = {j for _, j in model.temporal}
    for i in net.order():
        if i in drawn:
            x[:, i] = net.draw(rng, i, x, cdfs[i] if cdfs else net.cdf(i))
    out = states.copy()
    for i, j in model.temporal:
        out[:, i] = x[:, j]
    return out


def dediscretize(rng: np.random.Generator, bins: np.ndarray, edges: np.ndarray | None) -> np.ndarray:
    """Values uniformly within each bin's edges (a bin straddling zero: 0; categorical: the index)."""
    bins = np.asarray(bins)
    if edges is None:
        return bins.astype(float)
    lo, hi = edges[bins], edges[bins + 1]
    values = lo + (hi - lo) * rng.random(bins.shape)
    return np.where((lo < 0) & (hi > 0), 0.0, values)


def sample_series(model: Model, rng: np.random.Generator, m: int, seconds: int,
                  initial: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``m`` runs of ``seconds`` seconds: bins ``(m, seconds, n)`` and values ``(m, seconds, n)``."""
    n = len(model.initial.labels)
    states = sample_initial(model, rng, m) if initial is None else np.asarray(initial, dtype=np.int64)
    cdfs = {j: model.transition.cdf(j) for _, j in model.temporal}
    bins = np.zeros((m, seconds, n), dtype=np.int64)
    values = np.zeros((m, seconds, n))
    current = np.column_stack([dediscretize(rng, states[:, i], model.edges[i]) for i in range(n)])
    for t in range(seconds):
        if t:
            new = transition_step(model, rng, states, cdfs)
            redraw = (new != states) | (rng.random(states.shape) < model.resample_rates)
            fresh = np.column_stack([dediscretize(rng, new[:, i], model.edges[i]) for i in range(n)])
            current = np.where(redraw, fresh, current)
            states = new
        bins[:, t] = states
        values[:, t] = current
    return bins, values


def integrate(model: Model, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tracks ``(m, T, 3)`` (north, east, altitude in m) at 1 s from the values of
    :func:`sample_series`, and the speeds ``(m, T)`` in m/s; start at the origin heading north."""
    v0 = values[:, 0, model.index("v")] * KT_TO_M_S
    accel = values[:, :, model.index("\\dot v")] * KT_TO_M_S
    climb = values[:, :, model.index("\\dot h")] * FT_TO_M / 60.0
    turn = np.radians(values[:, :, model.index("\\dot \\psi")])
    alt0 = values[:, 0, model.index("L")] * FT_TO_M
    m, steps = values.shape[:2]
    zeros = np.zeros((m, 1))
    speed = v0[:, None] + np.hstack([zeros, np.cumsum(accel[:, :-1], axis=1)])
    heading = np.hstack([zeros, np.cumsum(turn[:, :-1], axis=1)])
    north = np.hstack([zeros, np.cumsum(speed[:, :-1] * np.cos(heading[:, :-1]), axis=1)])
    east = np.hstack([zeros, np.cumsum(speed[:, :-1] * np.sin(heading[:, :-1]), axis=1)])
    alt = alt0[:, None] + np.hstack([zeros, np.cumsum(climb[:, :-1], axis=1)])
    return np.stack([north, east, alt], axis=-1), speed


def sample_tracks(model: Model, rng: np.random.Generator, m: int, seconds: int, lowest_layer: bool = True,
                  batch: int = 8, tries: int = 50) -> np.ndarray:
    """``m`` tracks ``(m, seconds, 3)`` at 1 s, each starting in the lowest altitude layer (unless
    ``lowest_layer`` is False), rejected while their speed leaves the model's range."""
    layer = model.index("L")
    speed_edges = model.edges[model.index("v")]
    lo, hi = (speed_edges[0] * KT_TO_M_S, speed_edges[-1] * KT_TO_M_S) if speed_edges is not None else (0, np.inf)
    kept: list[np.ndarray] = []
    for _ in range(tries):
        if len(kept) >= m:
            break
        want = batch * (m - len(kept))
        initial = np.zeros((0, len(model.initial.labels)), dtype=np.int64)
        for _ in range(tries):  # the initial states first (cheap), then the runs of the few kept
            if len(initial) >= want:
                break
            drawn = sample_initial(model, rng, 4 * want)
            initial = np.vstack([initial, drawn[drawn[:, layer] == 0] if lowest_layer else drawn])
        initial = initial[:want]
        _, values = sample_series(model, rng, len(initial), seconds, initial)
        track, speed = integrate(model, values)
        good = np.all((speed > lo) & (speed < hi), axis=1)
        kept.extend(track[good])
    if len(kept) < m:
        raise ModelError(f"{model.name}: too few tracks of {seconds} s stay within the speed range")
    return np.stack(kept[:m])


# --- encounters --------------------------------------------------------------------------------

def _thin(times: np.ndarray, keep_also: int) -> np.ndarray:
    idx = set(range(0, len(times), THIN_S)) | {len(times) - 1, keep_also}
    return np.array(sorted(idx))


def build_encounter(rng: np.random.Generator, model: Model, own: dict, icao: str) -> tuple[dict, dict]:
    """An intruder dict (with a ``track``) for ``own`` and the geometry it was built with."""
    route_s = straight._route_time(own)
    seconds = int(math.ceil(route_s)) + 30
    t_c = int(rng.integers(40, int(min(100.0, 0.8 * route_s)) + 1))
    track = sample_tracks(model, rng, 1, seconds)[0]
    theta = float(rng.uniform(-math.pi, math.pi))
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    horiz = (track[:, :2] - track[t_c, :2]) @ rot.T
    where, direction = straight._nominal_position((own["north_m"], own["east_m"]), own["waypoints"],
                                                  own["speed_m_s"], t_c)
    vel = (horiz[t_c + 1] - horiz[t_c - 1]) / 2.0
    relative = own["speed_m_s"] * direction - vel
    norm = float(np.hypot(*relative))
    across = np.array([-relative[1], relative[0]]) / norm if norm > 1e-6 else np.array([-direction[1], direction[0]])
    miss_h = float(rng.uniform(0.0, 2.0 * straight.ZONE["r1_m"]))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    miss_v = float(rng.uniform(0.0, 100.0))
    up = 1.0 if rng.random() < 0.5 or own["alt_m"] - miss_v < MIN_ALT_M else -1.0
    horiz = horiz + where + sign * miss_h * across
    alt = np.maximum(own["alt_m"] + up * miss_v + track[:, 2] - track[t_c, 2], MIN_ALT_M)
    keep = _thin(np.arange(seconds), t_c)
    points = [{"t_s": float(t), "north_m": round(float(horiz[t, 0]), 1), "east_m": round(float(horiz[t, 1]), 1),
               "alt_m": round(float(alt[t]), 1)} for t in keep]
    geometry = {"t_c_s": t_c, "miss_h_m": miss_h, "miss_v_m": miss_v,
                "at_t_c": (float(horiz[t_c, 0]), float(horiz[t_c, 1]), float(alt[t_c])),
                "own_at_t_c": (float(where[0]), float(where[1]), own["alt_m"])}
    return {"icao": icao, "track": points}, geometry


def generate_model(name: str, n: int, seed: int, directory: str | os.PathLike | None = None,
                   with_geometry: bool = False) -> list[dict]:
    """``n`` encounters with an intruder from model ``name``; ids ``<name>-<k>`` (the category is the
    model). ``straight`` is :func:`companion.evaluation.encounters.generate`, unchanged."""
    if name == "straight":
        return straight.generate(n, seed)
    model = read_model(name, directory)
    rng = np.random.default_rng(seed)
    return [model_encounter(rng, model, name, k, with_geometry) for k in range(n)]


def model_encounter(rng: np.random.Generator, model, name: str, k: int, with_geometry: bool = False) -> dict:
    """Encounter ``k`` of model ``name`` drawn from ``rng``: a random drone route, an intruder from the model."""
    own = straight._ownship(rng)
    intruder, geometry = build_encounter(rng, model, own, straight.icao_address(0xB00000, k))
    encounter = {"id": f"{name}-{k:05d}", "ownship": own, "intruders": [intruder], "zone": dict(straight.ZONE)}
    if with_geometry:
        encounter["geometry"] = geometry
    return encounter


# --- encounters by index: any range, any split, the same encounters ----------------------------

@dataclass(frozen=True)
class _CachedNetwork(Network):
    """A :class:`Network` that remembers its order, parents and CDFs (pure functions of the file):
    the same numbers, drawn in the same order, without recomputing them at every draw."""

    def _memo(self, key, make):
        memo = self.__dict__.setdefault("_cache", {})
        if key not in memo:
            memo[key] = make()
        return memo[key]

    def parents(self, i: int) -> np.ndarray:
        return self._memo(("parents", i), lambda: Network.parents(self, i))

    def order(self) -> list[int]:
        return list(self._memo("order", lambda: Network.order(self)))

    def cdf(self, i: int, prior: float = PRIOR) -> np.ndarray:
        return self._memo(("cdf", i, prior), lambda: Network.cdf(self, i, prior))


def _cached(model: Model) -> Model:
    nets = [_CachedNetwork(n.labels, n.graph, n.bins, n.tables) for n in (model.initial, model.transition)]
    return Model(model.name, nets[0], nets[1], model.edges, model.resample_rates, model.temporal)


_READ: dict[tuple[str, str | None], Model] = {}


def _read_cached(name: str, directory: str | os.PathLike | None) -> Model:
    key = (name, None if directory is None else str(directory))
    if key not in _READ:
        _READ[key] = _cached(read_model(name, directory))
    return _READ[key]


def index_generator(seed: int, k: int) -> np.random.Generator:
    """Encounter ``k``'s own generator: child ``k`` of ``seed``'s seed sequence (``SeedSequence(seed).spawn``)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k,)))


def generate_range(name: str, seed: int, start: int, stop: int, directory: str | os.PathLike | None = None,
                   with_geometry: bool = False) -> list[dict]:
    """Encounters ``start`` to ``stop - 1`` of model ``name`` (``straight`` or a key of :data:`MODEL_FILES`),
    each drawn from its own generator (:func:`index_generator`: ``seed`` and its index), so that any split
    of ``range(n)`` into ranges gives the same encounters: for the workers of a distributed evaluation.
    The ids, categories and kinds of geometry are :func:`generate_model`'s; the draws are not (its one
    generator runs through the whole set), so ``generate_range(name, seed, 0, n)`` is a set of its own."""
    if start < 0 or stop < start:
        raise ValueError(f"bad index range {start}..{stop}")
    if name == "straight":
        return [straight.encounter(index_generator(seed, k), k) for k in range(start, stop)]
    model = _read_cached(name, directory)
    return [model_encounter(index_generator(seed, k), model, name, k, with_geometry) for k in range(start, stop)]
