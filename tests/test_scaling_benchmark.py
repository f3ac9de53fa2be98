"""The long-recordings benchmark (benchmarks/scaling.py) runs at a tiny size and writes JSON."""

import json

import numpy as np

from benchmarks import scaling


def test_scaling_benchmark_quick_tiny(tmp_path, capsys):
    out = tmp_path / "scaling.json"
    result = scaling.main(
        ["--quick", "--max-steps", "1000", "--bandwidth-mib", "8", "--out", str(out)]
    )
    saved = json.loads(out.read_text())
    assert saved["throughput"] == json.loads(json.dumps(result["throughput"]))
    rows = saved["throughput"]
    assert [(r["T"], r["dtype"]) for r in rows] == [
        (100, "float32"),
        (100, "float64"),
        (1000, "float32"),
        (1000, "float64"),
    ]
    for r in rows:
        assert 0 < r["distinct_rows"] <= r["T"] and r["bucket"] >= r["distinct_rows"]
        assert all(r[f"{form}_s"] > 0 for form in ("layout", "steps", "rows"))
        # the three forms compute the same log-likelihood
        assert r["rows_minus_layout_rel"] < (1e-5 if r["dtype"] == "float32" else 1e-12)
        assert r["float32_error"] < 1e-4
    assert saved["bandwidth"]["copy_gb_s"] > 0 and saved["bandwidth"]["triad_gb_s"] > 0
    assert "jax_devices" in saved["machine"]
    printed = capsys.readouterr().out
    assert "memory bandwidth" in printed and f"wrote {out}" in printed


def test_tiled_trajectories_have_the_asked_number_of_rows(tmp_path):
    traj, layout = scaling.write_long_trajectories(2500, tmp_path, n_trials=4)
    lines = traj.read_text().splitlines()
    assert len(lines) == 2501 and lines[0].startswith("subject,trial")
    subjects = {line.split(",")[0] for line in lines[1:]}
    assert len(subjects) == int(np.ceil(2500 / (4 * 301)))
    assert layout.exists()
