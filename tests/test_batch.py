"""bonevat batch: a TOML library baked by a process pool and by a Dask cluster, up-to-date items skipped."""

from __future__ import annotations

import json
import os
import shutil

import pytest
from conftest import asset
from rigs import chain_rig

from bonevat.batch import read_manifest, run_batch
from bonevat.cli import main
from bonevat.errors import InputError


@pytest.fixture
def library(tmp_path):
    (tmp_path / "chars").mkdir()
    shutil.copy(asset("CesiumMan"), tmp_path / "chars" / "cesium.glb")
    (tmp_path / "chars" / "chain.glb").write_bytes(chain_rig(4)[0].glb())
    (tmp_path / "library.toml").write_text("""
[defaults]
output_dir = "baked"
fps = 20

[[skeleton]]
name = "cesium"
sources = ["chars/cesium.glb"]
precision = "float"

[[skeleton]]
name = "chain"
sources = ["chars/chain*.glb"]
mode = "dqs"
""")
    return tmp_path


def test_batch_bakes_then_skips_what_is_up_to_date(library, capsys):
    manifest = library / "library.toml"
    assert main(["batch", str(manifest), "--jobs", "2"]) == 0
    out = capsys.readouterr().out
    assert "cesium" in out and "chain" in out and out.count("baked") == 2
    meta = json.loads((library / "baked" / "chain" / "bonevat.json").read_text())
    assert meta["mode"] == "dqs" and meta["fps"] == 20 and meta["build_hash"]
    assert main(["batch", str(manifest)]) == 0
    assert capsys.readouterr().out.count("up to date") == 2
    # a changed source is baked again; the other stays
    (library / "chars" / "chain.glb").write_bytes(chain_rig(5)[0].glb())
    outcomes = run_batch(read_manifest(manifest))
    assert [o.status for o in outcomes] == ["up to date", "baked"]


def test_batch_on_a_local_dask_cluster(library):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        outcomes = run_batch(
            read_manifest(library / "library.toml"), executor="dask", scheduler=cluster.scheduler_address
        )
    assert [(o.name, o.status) for o in outcomes] == [("cesium", "baked"), ("chain", "baked")]
    assert (library / "baked" / "cesium" / "bonevat.json").exists()


def test_a_failing_item_is_reported_and_the_others_bake(library, capsys):
    (library / "chars" / "broken.glb").write_bytes(b"not a glb")
    with open(library / "library.toml", "a") as f:
        f.write('\n[[skeleton]]\nname = "broken"\nsources = ["chars/broken.glb"]\n')
    assert main(["batch", str(library / "library.toml")]) == 2
    out = capsys.readouterr().out
    assert "failed: " in out and "broken.glb: not a GLB file" in out
    assert (library / "baked" / "cesium" / "bonevat.json").exists()
    assert not (library / "baked" / "broken").exists()


@pytest.mark.parametrize(
    "text, problem",
    [
        ("[[skeleton]]\nname = 'x'\nsources = ['nothing/*.glb']\n", "no file matches"),
        ("[defaults]\nspeed = 2\n[[skeleton]]\nsources = ['a.glb']\n", "unknown option"),
        ("[[skeleton\n", "not valid TOML"),
        ("[defaults]\nfps = 30\n", "no [[skeleton]] items"),
    ],
)
def test_bad_manifests_name_the_problem(tmp_path, text, problem):
    path = tmp_path / "lib.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=problem.replace("[", r"\[")):
        read_manifest(path)


def _worker_blas_threads() -> list[int]:
    from threadpoolctl import threadpool_info

    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_workers_share_the_cores_among_their_blas_pools():
    """Each pool worker's BLAS threads are those the initializer sets (the machine's cores shared
    out by default): jobs × threads never oversubscribes the cores."""
    from concurrent.futures import ProcessPoolExecutor

    from bonevat.batch import _limit_blas, worker_blas_threads

    assert worker_blas_threads(4, cores=16) == 4
    assert worker_blas_threads(3, cores=2) == 1 and worker_blas_threads(1, cores=8) == 8
    with ProcessPoolExecutor(max_workers=1, initializer=_limit_blas, initargs=(1,)) as pool:
        limited = pool.submit(_worker_blas_threads).result()
    with ProcessPoolExecutor(max_workers=1) as pool:
        default = pool.submit(_worker_blas_threads).result()
    assert limited and all(n == 1 for n in limited)
    if (os.cpu_count() or 1) > 1:  # the limit changed something: unlimited, the pool is larger
        assert max(default) > 1
