"""Your own experiment from the command line: world files, recorded worlds, own Q-tables."""

import json

import numpy as np
import pandas as pd
import pytest
from scipy.special import logsumexp

from bayes_modirl.workflow.cli import main

FOUR = """
[layout]
counts = { target = 20, coin = 12, obstacle = 20 }
[transitions]
samples = 400
[[modules]]
name = "target"
objects = "target"
reward = "collect"
[[modules]]
name = "coin"
objects = "coin"
reward = "collect"
[[modules]]
name = "obstacle"
objects = "obstacle"
reward = "avoid"
[[modules]]
name = "walkway"
reward = "stay-on"
"""
TRUE = {"target": 0.35, "coin": 0.15, "obstacle": 0.3, "walkway": 0.2}


def run(*argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    """A four-module study simulated, encoded and fitted through the command line."""
    folder = tmp_path_factory.mktemp("four")
    world = folder / "w.toml"
    world.write_text(FOUR)
    weights = ",".join(f"{k}={v}" for k, v in TRUE.items())
    assert main(["simulate", "--world", str(world), "--weights", weights, "--eta", "30",
                 "--trials", "4", "--steps", "300", "--seed", "1", "--out",
                 str(folder / "sim")]) == 0  # fmt: skip
    steps = folder / "steps.csv"
    assert main(["encode", str(folder / "sim/trajectories.csv"),
                 str(folder / "sim/layout.csv"), "--world", str(world), "--out",
                 str(steps)]) == 0  # fmt: skip
    return folder, world, steps


def test_four_module_world_recovers_its_weights(four, capsys):
    folder, world, steps = four
    sim = pd.read_csv(folder / "sim/steps.csv")
    enc = pd.read_csv(steps)
    assert list(enc.columns) == ["subject", "trial", "step", "action",
                                 *(f"s_{m}" for m in TRUE)]  # fmt: skip
    assert sim.equals(enc)  # the encoder reproduces the simulator's states and actions
    assert set(pd.read_csv(folder / "sim/layout.csv")["kind"]) == {
        "target", "coin", "obstacle", "path"}  # fmt: skip
    # NUTS with eta free, the fit's default
    code, out, _ = run("fit", steps, "--world", world, "--draws", "500", "--warmup", "500",
                       "--chains", "2", "--json", capsys=capsys)  # fmt: skip
    assert code == 0
    res = json.loads(out)
    assert res["modules"] == list(TRUE)
    assert [m["name"] for m in res["world"]["modules"]] == list(TRUE)
    w = res["fits"][0]["weights"]
    for n, (name, truth) in enumerate(TRUE.items()):
        assert w["hdi_low"][n] <= truth <= w["hdi_high"][n], (name, w)


def test_steps_under_another_world_are_refused(four, capsys, tmp_path):
    _, _, steps = four
    default = tmp_path / "default.toml"
    assert main(["world", "--out", str(default)]) == 0
    code, _, err = run("fit", steps, "--world", default, "--method", "mle", "--eta", "30",
                       capsys=capsys)  # fmt: skip
    assert code == 2
    assert "encoded under the world recorded in steps.world.toml" in err
    assert "\n" not in err.strip()


def test_recorded_world_is_used_without_world_option(four, capsys):
    _, _, steps = four
    code, out, _ = run("fit", steps, "--method", "mle", "--eta", "30", "--json", capsys=capsys)
    assert code == 0
    assert json.loads(out)["modules"] == list(TRUE)


def test_without_a_recorded_world_the_columns_must_match(four, capsys, tmp_path):
    """Steps copied without their world file: the default world's columns are missing."""
    _, _, steps = four
    lone = tmp_path / "steps.csv"
    lone.write_text(steps.read_text())
    code, _, err = run("fit", lone, "--method", "mle", "--eta", "30", capsys=capsys)
    assert code == 2 and "column 's_coin' is the state of a module" in err


def test_default_world_file_reproduces_the_default_exactly(tmp_path, capsys):
    world = tmp_path / "world.toml"
    assert main(["world", "--out", str(world)]) == 0
    outs = []
    for extra in ([], ["--world", str(world)]):
        sim = tmp_path / f"sim{len(extra)}"
        assert main(["simulate", "--weights", "0.5,0.3,0.2", "--trials", "2", "--steps",
                     "120", "--seed", "4", "--out", str(sim), *extra]) == 0  # fmt: skip
        capsys.readouterr()
        assert main(["fit", str(sim / "steps.csv"), "--method", "mle", "--eta", "30",
                     "--json", *extra]) == 0  # fmt: skip
        fit = json.loads(capsys.readouterr().out)
        files = {f: (sim / f).read_bytes() for f in ("trajectories.csv", "layout.csv",
                                                     "steps.csv", "steps.world.toml")}  # fmt: skip
        outs.append((files, fit["fits"][0]["weights"], fit["world"]))
    assert outs[0] == outs[1]


def grid_task(rng, n_steps=1500, weights=(0.6, 0.3, 0.1), eta=8.0):
    """A task that is not walking: a 6 × 6 grid, four moves, three modules.

    ``goal_a`` and ``goal_b`` pay 1 for reaching their cell (36 states each); ``left``
    pays 1 for every step that ends in the left half, and sees only the column (6 states).
    Q-tables by value iteration here; actions drawn by softmax of the weighted sum.
    """
    size, moves = 6, np.array([[0, 1], [1, 0], [0, -1], [-1, 0]])
    cells = np.array([(x, y) for x in range(size) for y in range(size)])
    nxt = np.clip(cells[:, None] + moves[None], 0, size - 1)  # (36, 4, 2)
    nxt_i = nxt[..., 0] * size + nxt[..., 1]

    def solve(reward, gamma=0.8):
        q = np.zeros((size * size, 4))
        for _ in range(300):
            q = reward + gamma * q.max(axis=1)[nxt_i]
        return q

    qa = solve((nxt_i == 5 * size + 5).astype(float))
    qb = solve((nxt_i == 0 * size + 5).astype(float))
    q_left = solve((nxt[..., 0] < size // 2).astype(float))
    # 'left' depends on the column only: its table by column
    q_col = np.stack([q_left[x * size] for x in range(size)])
    s = rng.integers(size * size, size=n_steps)
    logits = eta * (weights[0] * qa[s] + weights[1] * qb[s] + weights[2] * q_col[s // size])
    p = np.exp(logits - logsumexp(logits, axis=1, keepdims=True))
    a = np.array([rng.choice(4, p=row) for row in p])
    rows = []
    for name, q in (("goal_a", qa), ("goal_b", qb), ("left", q_col)):
        for st in range(len(q)):
            rows += [(name, st, act, q[st, act]) for act in range(4)]
    qtab = pd.DataFrame(rows, columns=["module", "state", "action", "q"])
    steps = pd.DataFrame({
        "subject": np.where(np.arange(n_steps) < n_steps // 2, "P1", "P2"),
        "trial": np.arange(n_steps) // 100, "step": np.arange(n_steps) % 100, "action": a,
        "s_goal_a": s, "s_goal_b": s, "s_left": s // size,
    })  # fmt: skip
    return qtab, steps


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    folder = tmp_path_factory.mktemp("grid")
    qtab, steps = grid_task(np.random.default_rng(0))
    qtab.to_csv(folder / "q.csv", index=False)
    steps.to_csv(folder / "steps.csv", index=False)
    return folder


def test_own_qtables_fit_a_task_that_is_not_walking(grid, capsys):
    code, out, _ = run("fit", grid / "steps.csv", "--qtables", grid / "q.csv", "--eta", "8",
                       "--draws", "400", "--warmup", "300", "--chains", "2", "--json",
                       capsys=capsys)  # fmt: skip
    assert code == 0, out
    res = json.loads(out)
    assert res["modules"] == ["goal_a", "goal_b", "left"] and res["world"] is None
    w = res["fits"][0]["weights"]
    for n, truth in enumerate((0.6, 0.3, 0.1)):
        assert w["hdi_low"][n] <= truth <= w["hdi_high"][n], w
        assert abs(w["mean"][n] - truth) < 3 * w["sd"][n]


@pytest.mark.filterwarnings("ignore::bayes_modirl.inference.diagnostics.SamplerWarning")
@pytest.mark.parametrize(
    "extra",
    [
        ["--method", "mle"],
        ["--method", "mle", "--eta", "free"],
        ["--method", "gridwalk", "--delta", "0.1", "--draws", "300", "--chains", "2"],
        ["--method", "paper-ml"],
        ["--method", "paper-rml"],
        ["--method", "mle", "--by-subject"],
        pytest.param(  # the CLI hierarchical path: test_hierarchical.py::test_cli_hierarchical_json
            ["--hierarchical", "--draws", "60", "--warmup", "60", "--chains", "1"],
            marks=pytest.mark.slow,
        ),
    ],
)
def test_every_method_runs_on_own_qtables(grid, capsys, extra):
    eta = [] if "--eta" in extra else ["--eta", "8"]
    code, out, err = run("fit", grid / "steps.csv", "--qtables", grid / "q.csv", *eta, *extra,
                         "--json", capsys=capsys)  # fmt: skip
    assert code == 0, err
    fits = json.loads(out)["fits"]
    assert all(len(f["weights"]["mean"]) == 3 for f in fits)
    if extra[:2] == ["--method", "mle"] and len(extra) == 2:
        assert abs(fits[0]["weights"]["mean"][0] - 0.6) < 4 * fits[0]["weights"]["sd"][0]


def test_own_qtables_mismatches_are_one_clear_error(grid, capsys, tmp_path):
    steps = pd.read_csv(grid / "steps.csv")
    bad = tmp_path / "steps.csv"
    steps.rename(columns={"s_left": "s_right"}).to_csv(bad, index=False)
    code, _, err = run("fit", bad, "--qtables", grid / "q.csv", "--method", "mle", "--eta",
                       "8", capsys=capsys)  # fmt: skip
    assert code == 2 and "s_left" in err
    steps.assign(s_left=6).to_csv(bad, index=False)  # the 'left' module has states 0..5
    code, _, err = run("fit", bad, "--qtables", grid / "q.csv", "--method", "mle", "--eta",
                       "8", capsys=capsys)  # fmt: skip
    assert code == 2 and "column 's_left'" in err and "0..5" in err
    steps.assign(action=4).to_csv(bad, index=False)
    code, _, err = run("fit", bad, "--qtables", grid / "q.csv", "--method", "mle", "--eta",
                       "8", capsys=capsys)  # fmt: skip
    assert code == 2 and "column 'action'" in err
    q = pd.read_csv(grid / "q.csv")
    q.iloc[:-1].to_csv(tmp_path / "q.csv", index=False)
    code, _, err = run("fit", grid / "steps.csv", "--qtables", tmp_path / "q.csv", "--method",
                       "mle", "--eta", "8", capsys=capsys)  # fmt: skip
    assert code == 2 and "module 'left'" in err and "each once" in err


def test_simulate_with_an_action_bias(tmp_path, capsys):
    out = tmp_path / "sim"
    code, _, _ = run("simulate", "--weights", "0.5,0.3,0.2", "--action-bias", "0,0,1.5,0,0",
                     "--trials", "1", "--steps", "20", "--out", out, capsys=capsys)  # fmt: skip
    assert code == 0
    truth = json.loads((out / "truth.json").read_text())
    assert np.allclose(truth["action_bias"], [-0.3, -0.3, 1.2, -0.3, -0.3])
    code, _, err = run("simulate", "--weights", "0.5,0.3,0.2", "--action-bias", "0,1.5",
                       "--out", tmp_path / "bad", capsys=capsys)  # fmt: skip
    assert code == 2 and "action bias: expected 5 finite numbers" in err
    assert not (tmp_path / "bad").exists()


def test_saved_fits_record_their_world(four, capsys, tmp_path):
    import xarray as xr

    _, _, steps = four
    out = tmp_path / "fit"
    code, _, _ = run("fit", steps, "--method", "mle", "--eta", "30", "--out", out, capsys=capsys)
    assert code == 0
    saved = json.loads((out / "fit.json").read_text())
    assert [m["name"] for m in saved["world"]["modules"]] == list(TRUE)
    with xr.open_datatree(out / "fit.nc", engine="h5netcdf") as tree:
        assert json.loads(tree.attrs["world"]) == saved["world"]
    from bayes_modirl.workflow.fit import load_fit

    assert load_fit(out).world == saved["world"]
