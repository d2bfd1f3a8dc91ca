# SPDX-License-Identifier: Apache-2.0
"""Sweeps on real Dask clusters: worker count, block size, a killed worker, resume, the CLI."""

from __future__ import annotations

import json
import os
import signal
import socket
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
import yaml

from braitenberg_ros.analysis import read_moments_csv
from braitenberg_ros.cli import main
from braitenberg_ros.engines.blocks import LEAF
from braitenberg_ros.sweeps import load_sweep, parse_sweep, run_sweep
from braitenberg_ros.sweeps.store import flatten, read_point

distributed = pytest.importorskip("distributed")
pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parents[1]
FIG3 = ROOT / "config" / "fig3_moments.yaml"
SWEEPS = ROOT / "config" / "sweeps"


def _cluster(n: int):
    cluster = distributed.LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
    )
    return cluster, distributed.Client(cluster)


def _serve(n: int):
    cluster, client = _cluster(n)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


@pytest.fixture(scope="module")
def two_workers():
    yield from _serve(2)


@pytest.fixture(scope="module")
def one_worker():
    yield from _serve(1)


SOURCE = {
    "scenario": str(FIG3),
    "paths": 3 * LEAF + 20,
    "seed": 4,
    "radius": 2.5,
    "fixed": {"duration": 3.0},
    "grid": {"noise.sigma0": [0.1, 0.3], "connection.a1": [1.0, 1.2]},
}


def _source_sweep():
    return parse_sweep(SOURCE, "test-sweep.yaml", ROOT)


def _arrays(out: Path) -> dict[str, dict[str, np.ndarray]]:
    res = {}
    for d in sorted((out / "points").iterdir()):
        if d.name.startswith("."):  # damaged copies set aside, temporary directories
            continue
        with np.load(d / "stats.npz") as z:
            res[d.name] = {k: z[k] for k in z.files}
    return res


def _table(out: Path) -> pd.DataFrame:
    """points.csv without the closures' wall-clock timings (the only non-reproducible cells)."""
    df = pd.read_csv(out / "points.csv")
    return df[[c for c in df.columns if not c.endswith("wall_time_s")]]


def _assert_same_results(a: Path, b: Path) -> None:
    ta, tb = _table(a), _table(b)
    assert list(ta.columns) == list(tb.columns)
    pd.testing.assert_frame_equal(ta, tb, check_exact=True)
    xa, xb = _arrays(a), _arrays(b)
    assert xa.keys() == xb.keys()
    for key in xa:
        for name in xa[key]:
            assert np.array_equal(xa[key][name], xb[key][name]), (key, name)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, two_workers) -> Path:
    out = tmp_path_factory.mktemp("ref") / "sweep"
    run = run_sweep(_source_sweep(), out, client=two_workers, block_paths=2 * LEAF, plots=False)
    assert sorted(run.computed) == [0, 1, 2, 3]
    return out


def test_one_or_two_workers_and_any_block_size_give_identical_tables(
    tmp_path: Path, reference: Path, one_worker
) -> None:
    for block in (LEAF, 4 * LEAF):
        out = tmp_path / f"b{block}"
        run = run_sweep(_source_sweep(), out, client=one_worker, block_paths=block, plots=False)
        assert sorted(run.computed) == [0, 1, 2, 3]
        _assert_same_results(out, reference)
    df = pd.read_parquet(reference / "points.parquet")
    assert list(df["noise.sigma0"]) == [0.1, 0.1, 0.3, 0.3]
    assert (df["paths"] == 3 * LEAF + 20).all()
    frac = df["outcomes.fraction_within_radius_at_end"]
    assert ((frac > 0) & (frac < 1)).all()  # the outcome is informative, not 0 or 1
    ds = xr.open_dataset(reference / "moments.nc")
    assert ds["mean_x"].dims == ("point", "t") and ds.sizes["point"] == 4
    # the standard errors of the dataset are those of the merged statistics (4th moments)
    i = int(np.argmax(ds["t"].values >= 2.0))
    ref = pd.read_csv(reference / "points.csv")
    st = read_point(reference, ref["key"][0])["stats"]
    assert ds["cov_thetatheta_se"].values[0, i] == st.cov_se[i, 2, 2] > 0
    assert np.array_equal(
        ds["first_passage"].sum("t").values / ds["n"].values, df["outcomes.fraction_reached"].values
    )


def test_a_killed_worker_leaves_the_result_unchanged(
    tmp_path: Path, reference: Path, two_workers
) -> None:
    client = two_workers
    pids = client.run(os.getpid)
    victim = max(pids.values())
    killed: list[int] = []

    def kill_once(n: int) -> None:  # after the first finished block: the sweep is busy
        if not killed:
            os.kill(victim, signal.SIGKILL)
            killed.append(n)

    out = tmp_path / "killed"
    run = run_sweep(
        _source_sweep(), out, client=client, block_paths=LEAF, plots=False, on_paths=kill_once
    )
    assert killed and sorted(run.computed) == [0, 1, 2, 3]
    assert victim not in client.run(os.getpid).values()  # it died; the nanny replaced it
    _assert_same_results(out, reference)


def test_resume_after_an_interruption_computes_only_the_missing_points(
    tmp_path: Path, reference: Path, two_workers
) -> None:
    out = tmp_path / "resumed"

    def interrupt(index: int, row: dict) -> None:
        raise KeyboardInterrupt  # Ctrl-C as the first point is stored

    with pytest.raises(KeyboardInterrupt):
        run_sweep(_source_sweep(), out, client=two_workers, plots=False, on_point=interrupt)
    done = pd.read_csv(out / "points.csv")
    assert len(done) == 1  # the finished point is in the table; the others were in flight
    first = int(done["point"][0])
    assert not list((out / "points").glob(".tmp-*"))
    run = run_sweep(_source_sweep(), out, client=two_workers, plots=False)
    assert run.skipped == [first]
    assert sorted(run.computed) == sorted({0, 1, 2, 3} - {first})
    _assert_same_results(out, reference)
    again = run_sweep(_source_sweep(), out, client=two_workers, plots=False)
    assert again.computed == [] and again.skipped == [0, 1, 2, 3]
    recorded = json.loads((out / "sweep.json").read_text())
    assert [p["key"] for p in recorded["points"]] == pd.read_csv(out / "points.csv")["key"].tolist()


def _flip_byte(f: Path) -> None:
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0x01
    f.write_bytes(bytes(data))


def _truncate(f: Path) -> None:
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])


def _alter_value(f: Path) -> None:  # one digit of one number changed, the size kept
    data = bytearray(f.read_bytes())
    i = data.index(b"0.", len(data) // 2)
    data[i] = ord("1")
    f.write_bytes(bytes(data))


DAMAGE = {
    "stats.npz flipped": ("stats.npz", _flip_byte, "stats.npz does not match its sha256"),
    "summary.json truncated": ("summary.json", _truncate, "summary.json has"),
    "moments.csv deleted": ("moments.csv", Path.unlink, "moments.csv is missing"),
    "theory.csv altered": ("theory.csv", _alter_value, "theory.csv does not match"),
    "point.json truncated": ("point.json", _truncate, "point.json has"),
    "checksums.json deleted": ("checksums.json", Path.unlink, "checksums.json is missing"),
    "stats.npz truncated": ("stats.npz", _truncate, "stats.npz has"),
    "moments.csv altered": ("moments.csv", _alter_value, "moments.csv does not match"),
}


@pytest.mark.parametrize("kinds", [list(DAMAGE)[:4], list(DAMAGE)[4:]], ids=["a", "b"])
def test_a_damaged_stored_point_is_recomputed_with_a_warning(
    tmp_path: Path, reference: Path, two_workers, caplog, kinds
) -> None:
    import shutil

    out = tmp_path / "damaged"
    shutil.copytree(reference, out)
    keys = pd.read_csv(reference / "points.csv")["key"].tolist()
    for key, kind in zip(keys, kinds, strict=True):  # one kind of damage per point
        name, damage, _ = DAMAGE[kind]
        damage(out / "points" / key / name)
    caplog.set_level("WARNING")
    run = run_sweep(_source_sweep(), out, client=two_workers, plots=False)
    assert sorted(run.computed) == [0, 1, 2, 3] and run.skipped == []
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    for key, kind in zip(keys, kinds, strict=True):
        assert any(key in m and DAMAGE[kind][2] in m and "recomputing" in m for m in warned), (
            kind,
            key,
            "\n".join(warned),
        )
        assert (out / "points" / f".damaged-{key}").is_dir()  # kept aside, not deleted
    _assert_same_results(out, reference)
    again = run_sweep(_source_sweep(), out, client=two_workers, plots=False)
    assert again.computed == [] and again.skipped == [0, 1, 2, 3]


def test_the_cli_ships_the_sweep_to_a_running_scheduler(
    tmp_path: Path, reference: Path, two_workers
) -> None:
    sweep = tmp_path / "s.yaml"
    sweep.write_text(yaml.safe_dump(SOURCE, sort_keys=False))  # the grid order is the rows'
    out = tmp_path / "o"
    assert (
        main(["sweep", str(sweep), "--out", str(out), "--scheduler", two_workers.scheduler.address])
        == 0
    )
    _assert_same_results(out, reference)
    assert (out / "sweep.png").is_file()  # a 2-D grid: heat maps


def test_unreachable_scheduler_fails_within_seconds(tmp_path: Path, caplog) -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "o"
    t0 = time.monotonic()
    rc = main(
        [
            "sweep",
            str(SWEEPS / "gradient_kappa.yaml"),
            "--out",
            str(out),
            "--scheduler",
            f"tcp://127.0.0.1:{port}",
            "--connect-timeout",
            "2",
        ]
    )
    assert rc == 2
    assert time.monotonic() - t0 < 30  # generous on a busy machine; the point is: no hang
    msg = " ".join(r.getMessage() for r in caplog.records if r.levelname == "ERROR")
    assert f"tcp://127.0.0.1:{port}" in msg and "cannot connect" in msg
    assert not out.exists()


class _Peers:
    """Servers on 127.0.0.1 that are not Dask schedulers, each in a daemon thread."""

    @staticmethod
    def http():
        import http.server
        import threading

        srv = http.server.ThreadingHTTPServer(
            ("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler
        )
        threading.Thread(target=srv.serve_forever, daemon=True).start()
        return srv, srv.server_address[1]

    @staticmethod
    def greeter(payload: bytes):
        """Accept connections and send ``payload`` first (as a scheduler sends its handshake)."""
        import socketserver
        import threading

        class Greet(socketserver.BaseRequestHandler):
            def handle(self) -> None:
                self.request.sendall(payload)
                time.sleep(5)

        srv = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Greet)
        srv.daemon_threads = True
        threading.Thread(target=srv.serve_forever, daemon=True).start()
        return srv, srv.server_address[1]


@pytest.mark.parametrize("peer", ["http", "huge-frame", "garbage"])
def test_a_peer_that_is_not_a_scheduler_is_exit_2_within_the_timeout(
    tmp_path: Path, caplog, peer: str
) -> None:
    """Exit 2 naming the address, within the timeout, for any peer but a scheduler.

    An HTTP server used to run past the timeout; a peer sending 8 0xff bytes made
    distributed allocate 3 EiB (MemoryError traceback).
    """
    if peer == "http":
        srv, port = _Peers.http()
    else:
        srv, port = _Peers.greeter(
            b"\xff" * 8 if peer == "huge-frame" else b"\x10" + b"\x00" * 7 + b"not dask, sixteen"
        )
    try:
        out = tmp_path / "o"
        t0 = time.monotonic()
        rc = main(
            [
                "sweep",
                str(SWEEPS / "gradient_kappa.yaml"),
                "--out",
                str(out),
                "--scheduler",
                f"tcp://127.0.0.1:{port}",
                "--connect-timeout",
                "1.5",
            ]
        )
        took = time.monotonic() - t0
    finally:
        srv.shutdown()
    assert rc == 2
    assert took < 15  # 1.5 s plus the sweep file's validation on a loaded machine
    msg = " ".join(r.getMessage() for r in caplog.records if r.levelname == "ERROR")
    assert f"tcp://127.0.0.1:{port}" in msg
    assert ("not a Dask scheduler" in msg) if peer != "http" else ("HTTP server" in msg), msg
    assert not out.exists()


@pytest.mark.parametrize("value", ["nan", "-1", "0", "inf", "abc"])
def test_connect_timeout_must_be_finite_and_positive(tmp_path: Path, capsys, value) -> None:
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "sweep",
                str(SWEEPS / "gradient_kappa.yaml"),
                "--out",
                str(tmp_path / "o"),
                "--scheduler",
                "tcp://127.0.0.1:1",
                "--connect-timeout",
                value,
            ]
        )
    assert exc.value.code == 2
    assert "--connect-timeout" in capsys.readouterr().err
    from braitenberg_ros.sweeps import SweepError

    if value != "abc":
        with pytest.raises(SweepError, match="finite number of seconds > 0"):
            run_sweep(
                _source_sweep(),
                tmp_path / "o",
                scheduler="tcp://127.0.0.1:1",
                connect_timeout=float(value),
            )
    assert not (tmp_path / "o").exists()


def test_shipped_sweep_agrees_with_separate_simulate_runs(tmp_path: Path) -> None:
    """The CLI on a LocalCluster; each point's summary equals 'simulate' of that point."""
    doc = yaml.safe_load((SWEEPS / "gradient_kappa.yaml").read_text())
    doc["paths"] = 300
    doc["fixed"] = {"duration": 12.0}  # shorter, still past the stationary window's start
    doc["grid"] = {"noise.sigma0": doc["grid"]["noise.sigma0"][:2]}
    sweep = tmp_path / "kappa.yaml"
    sweep.write_text(yaml.safe_dump(doc).replace("../fig4a", str(ROOT / "config" / "fig4a")))
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "2"]) == 0
    table = pd.read_csv(out / "points.csv")
    assert (out / "sweep.png").is_file()
    spec = load_sweep(sweep)
    for point, row in zip(spec.points, table.to_dict("records"), strict=True):
        scn = point.scenario.replace(seed=int(row["seed"]))
        (tmp_path / f"p{point.index}.yaml").write_text(scn.to_yaml())
        sim = tmp_path / f"sim{point.index}"
        assert (
            main(
                [
                    "simulate",
                    str(tmp_path / f"p{point.index}.yaml"),
                    "--paths",
                    "300",
                    "--seed",
                    str(row["seed"]),
                    "--record-every",
                    str(spec.record_every),
                    "--out",
                    str(sim),
                    "--no-plots",
                ]
            )
            == 0
        )
        summary = flatten(json.loads((sim / "summary.json").read_text()))
        compared = 0
        for k, v in summary.items():
            if (
                k.startswith(("files.", "scenario."))
                or k.endswith("wall_time_s")
                or isinstance(v, bool)
                or not isinstance(v, (int, float))
            ):
                continue
            if v is None or (isinstance(v, float) and np.isnan(v)):
                continue
            assert row[k] == pytest.approx(v, rel=1e-10, abs=1e-14), k
            compared += 1
        assert compared > 20 and row["theory.von_mises_kappa"] > 1
        # all paths kept: the per-path outcome is the summary's statistic over all samples
        assert row["outcomes.stationary_wrapped_heading_variance"] == pytest.approx(
            row["monte_carlo.stationary_wrapped_heading_variance"], rel=1e-12
        )
        key = row["key"]
        a = read_moments_csv(out / "points" / key / "moments.csv")
        b = read_moments_csv(sim / "moments.csv")
        for col in ("mean_x", "mean_theta", "cov_thetatheta"):
            np.testing.assert_allclose(a[col], b[col], rtol=1e-11, atol=1e-15)
