"""The encounter-model sampler against the MIT Lincoln Laboratory parameter files' own counts.

The files are not in the repository (license and size): the tests read them from
$COMPANION_ENCOUNTER_MODELS, else /work/shared/encounter-models, and skip when neither is there.
"""

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from companion.cli import main
from companion.config.scenario import scenario_from_dict
from companion.evaluation import encounter_models as em
from companion.evaluation.encounters import _nominal_position, generate

MODELS_DIR = Path(os.environ.get(em.ENV_VAR) or "/work/shared/encounter-models")
needs_models = pytest.mark.skipif(not all((MODELS_DIR / f).is_file() for f in em.MODEL_FILES.values()),
                                  reason=f"encounter-model files not found in {MODELS_DIR} (set {em.ENV_VAR})")
TESTED = ("ga", "rotorcraft", "glider", "paraglider")
SAMPLES = 200_000


def _model(name):
    return em.read_model(name, MODELS_DIR)


def _exact_marginals(model):
    """Each initial variable's marginal under the network (counts + prior), by enumerating the joint."""
    net = model.initial
    grid = np.indices(tuple(net.bins)).reshape(len(net.bins), -1).T
    p = np.ones(len(grid))
    for i in range(len(net.bins)):
        table = net.tables[i] + em.PRIOR
        p *= (table / table.sum(axis=0))[grid[:, i], net.column(i, grid)]
    assert p.sum() == pytest.approx(1.0)
    return [np.bincount(grid[:, i], weights=p, minlength=net.bins[i]) for i in range(len(net.bins))]


@needs_models
@pytest.mark.parametrize("name", list(em.MODEL_FILES))
def test_every_file_parses_into_consistent_networks(name):
    m = _model(name)
    n0 = len(m.initial.labels)
    assert {"L", "v", "\\dot v", "\\dot h", "\\dot \\psi"} <= set(m.initial.labels)
    assert len(m.transition.labels) == n0 + 3 and len(m.temporal) == 3
    for i in range(n0):
        table = m.initial.tables[i]
        q = int(np.prod(m.initial.bins[m.initial.parents(i)]))
        assert table.shape == (m.initial.bins[i], q) and table.min() >= 0 and table.sum() > 0
        edges = m.edges[i]
        assert edges is None or (edges.size == m.initial.bins[i] + 1 and np.all(np.diff(edges) > 0))
    for t, t1 in m.temporal:
        assert m.transition.tables[t] is None and m.transition.tables[t1].shape[0] == m.transition.bins[t1]
    assert m.resample_rates.shape == (n0,)
    m.initial.order(), m.transition.order()  # acyclic


def test_a_malformed_file_is_refused():
    with pytest.raises(em.ModelError, match="labels_initial"):
        em.parse_model("# G_initial\n0\n", "bad")
    with pytest.raises(em.ModelError, match="COMPANION_ENCOUNTER_MODELS"):
        em.models_dir("/no/such/dir")


@needs_models
@pytest.mark.parametrize("name", TESTED)
def test_initial_marginals_match_the_counts(name):
    m = _model(name)
    draws = em.sample_initial(m, np.random.default_rng(123), SAMPLES)
    for i, exact in enumerate(_exact_marginals(m)):
        # the network's marginal (with the prior) is the counts' own marginal: a check of the layout too
        counts = m.initial.tables[i].sum(axis=1) / m.initial.tables[i].sum()
        assert np.abs(exact - counts).max() < 1e-3, m.initial.labels[i]
        seen = np.bincount(draws[:, i], minlength=m.initial.bins[i]) / SAMPLES
        tolerance = 5 * np.sqrt(exact * (1 - exact) / SAMPLES) + 1e-4
        assert np.all(np.abs(seen - exact) <= tolerance), (m.initial.labels[i], seen, exact)


@needs_models
@pytest.mark.parametrize("name", TESTED)
def test_transitions_stay_within_bins_and_follow_their_column(name):
    m = _model(name)
    rng = np.random.default_rng(7)
    states = em.sample_initial(m, rng, 20_000)
    dynamic = [t for t, _ in m.temporal]  # the (t) variables sit at the initial variables' indices
    for _ in range(5):
        new = em.transition_step(m, rng, states)
        assert np.all((new >= 0) & (new < m.initial.bins))
        static = [i for i in range(len(m.initial.labels)) if i not in dynamic]
        assert np.array_equal(new[:, static], states[:, static])
        states = new
    # one well-observed column of a dynamic variable drawn from the state at t alone, drawn many times
    n0 = len(m.initial.labels)
    k, (_, i) = next((k, tt) for k, tt in enumerate(m.temporal) if all(m.transition.parents(tt[1]) < n0))
    table = m.transition.tables[i]
    col = int(np.argmax(table.sum(axis=0)))
    from_col = np.zeros((1, len(m.transition.labels)), dtype=np.int64)
    rest = col
    for p in m.transition.parents(i):
        from_col[0, p], rest = rest % m.transition.bins[p], rest // m.transition.bins[p]
    assert m.transition.column(i, from_col)[0] == col
    x = np.repeat(from_col[:, :n0], SAMPLES, axis=0)
    got = em.transition_step(m, rng, x)[:, m.temporal[k][0]]
    expect = (table[:, col] + em.PRIOR) / (table[:, col] + em.PRIOR).sum()
    seen = np.bincount(got, minlength=len(expect)) / SAMPLES
    assert np.all(np.abs(seen - expect) <= 5 * np.sqrt(expect * (1 - expect) / SAMPLES) + 1e-4)


@needs_models
@pytest.mark.parametrize("name", TESTED)
def test_dediscretised_values_lie_within_their_bins(name):
    m = _model(name)
    bins, values = em.sample_series(m, np.random.default_rng(3), 300, 120)
    for i, edges in enumerate(m.edges):
        b, v = bins[:, :, i], values[:, :, i]
        if edges is None:
            assert np.array_equal(v, b)
            continue
        lo, hi = edges[b], edges[b + 1]
        assert np.all((v >= lo) & (v <= hi)), m.initial.labels[i]
        straddle = (lo < 0) & (hi > 0)
        assert np.all(v[straddle] == 0.0)
    tracks = em.sample_tracks(m, np.random.default_rng(4), 4, 200)
    assert tracks.shape == (4, 200, 3) and np.all(np.isfinite(tracks))
    step = np.hypot(*np.diff(tracks[:, :, :2], axis=1).transpose(2, 0, 1))
    v_edges = m.edges[m.index("v")]
    assert np.all(step < v_edges[-1] * em.KT_TO_M_S)  # 1 s steps at the model's speeds


@needs_models
@pytest.mark.parametrize("name", TESTED)
def test_the_intruder_meets_the_route_at_the_chosen_miss(name):
    for e in em.generate_model(name, 6, seed=21, directory=MODELS_DIR, with_geometry=True):
        g = e.pop("geometry")
        assert e["id"].startswith(f"{name}-")
        s = scenario_from_dict(e, "gen")
        (n, east, alt) = s.intruders[0].position_at(g["t_c_s"])
        own = e["ownship"]
        where, _ = _nominal_position((own["north_m"], own["east_m"]), own["waypoints"], own["speed_m_s"], g["t_c_s"])
        assert math.hypot(n - where[0], east - where[1]) == pytest.approx(g["miss_h_m"], abs=0.15)
        assert 0 <= g["miss_h_m"] <= 2 * em.straight.ZONE["r1_m"] and 0 <= g["miss_v_m"] <= 100
        assert abs(alt - own["alt_m"]) == pytest.approx(g["miss_v_m"], abs=0.06)
        track = e["intruders"][0]["track"]
        assert track[0]["t_s"] == 0 and track[-1]["t_s"] >= s.route_length_m() / own["speed_m_s"]
        assert min(p["alt_m"] for p in track) >= em.MIN_ALT_M


@needs_models
def test_same_seed_same_set():
    a = em.generate_model("glider", 5, seed=8, directory=MODELS_DIR)
    assert a == em.generate_model("glider", 5, seed=8, directory=MODELS_DIR)
    assert a != em.generate_model("glider", 5, seed=9, directory=MODELS_DIR)


def test_straight_is_todays_generator_byte_for_byte(tmp_path):
    text = "".join(json.dumps(e) + "\n" for e in generate(60, 3))
    # the generator as it was before --model (a change to it is a change to every published figure)
    assert hashlib.sha256(text.encode()).hexdigest() == "81159cddd433a8f53fd76a3f82976bfcbeb0eb2334e184b564b40c1a8e79957c"
    assert em.generate_model("straight", 60, 3) == generate(60, 3)
    default, named = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    assert main(["encounters", "generate", "--n", "60", "--seed", "3", "-o", str(default)]) == 0
    assert main(["encounters", "generate", "--n", "60", "--seed", "3", "-o", str(named), "--model", "straight"]) == 0
    assert default.read_text() == named.read_text() == text


def test_a_missing_models_dir_names_the_flag_and_the_variable(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv(em.ENV_VAR, raising=False)
    out = tmp_path / "x.jsonl"
    assert main(["encounters", "generate", "--n", "2", "--seed", "1", "-o", str(out), "--model", "ga"]) == 2
    err = capsys.readouterr().err
    assert "--models-dir" in err and em.ENV_VAR in err and not out.exists()
