"""An archive on a cluster that cannot see the client's files: real ``dask scheduler`` and ``dask worker``.

The scheduler and two workers are separate processes, each started in a folder of
its own and stopped by its pid. Each worker runs in its own mount namespace
(``unshare -m``) with a tmpfs mounted over the client's folder, so the clips, the
``kaihara.toml`` files and the mapping files are not there for it — as on machines
without a shared file system (the test checks that the workers see an empty folder
where the client sees its files). The archive then runs with a relative
``--mapping`` and a ``kaihara.toml`` naming a skeleton and a mapping: every clip must
render, with the keyframes the mappings give (and not those without them).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from _dask_util import stop_process_groups, wait_for_scheduler_file
from conftest import cli_env, run_cli

PY = sys.executable
BVH_MAPPING = 'family = "cmu-bvh"\n[landmarks]\nlhand = "LeftForeArm"\nrhand = "RightForeArm"\n'
ASF_MAPPING = '[landmarks]\nlhand = "lhumerus"\nrhand = "rhumerus"\n'


def _namespaces_available() -> str | None:
    """Why the workers cannot get a namespace of their own here (None: they can)."""
    if shutil.which("unshare") is None:
        return "unshare is not installed (util-linux)"
    probe = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c",
                            "mount -t tmpfs -o size=64k none /mnt"], capture_output=True, text=True, timeout=30)
    return None if probe.returncode == 0 else f"no mount namespace here: {probe.stderr.strip()[:200]}"


@pytest.fixture
def blind_cluster(tmp_path):
    """A scheduler and two workers that cannot see ``tmp_path / 'client'``; yields (address, pids, hidden)."""
    why = _namespaces_available()
    if why:
        if os.environ.get("CI") == "true":
            pytest.fail(f"the blind-cluster test needs mount namespaces (root, unshare): {why}")
        pytest.skip(why)
    dask = Path(PY).with_name("dask")
    hidden = tmp_path / "client"
    hidden.mkdir()
    procs, logs = [], []

    def start(name: str, argv: list[str]):
        here = tmp_path / name
        here.mkdir()
        log = open(here / "log.txt", "w")
        logs.append(log)
        procs.append(subprocess.Popen(argv, cwd=here, env=cli_env(), stdout=log, stderr=subprocess.STDOUT,
                                      start_new_session=True))

    sched_file = tmp_path / "scheduler.json"
    try:
        start("scheduler", [str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                            "--scheduler-file", str(sched_file)])
        wait_for_scheduler_file(sched_file)
        for i in range(2):
            worker = (f'exec "{dask}" worker --scheduler-file "{sched_file}" --nthreads 1 --nworkers 1 '
                      f'--host 127.0.0.1 --no-dashboard --memory-limit 0')
            # The client's folder is an empty tmpfs in the worker's own mount namespace.
            start(f"worker{i}", ["unshare", "-m", "--propagation", "private", "sh", "-c",
                                 f'mount -t tmpfs -o size=64k,mode=0755 none "{hidden}" && {worker}'])
        address = json.loads(sched_file.read_text())["address"]
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=120)
            pids = set(c.run(os.getpid).values())
        yield address, pids, hidden
    finally:
        stop_process_groups(procs, logs)


def test_workers_without_the_clients_files_get_mappings_and_settings(blind_cluster, cmu_dir, cmu_bvh_dir):
    import kaihara_kf as kk

    address, pids, client = blind_cluster
    src = client / "src"
    (src / "bvh").mkdir(parents=True)
    shutil.copyfile(cmu_bvh_dir / "02_01.bvh", src / "bvh" / "02_01.bvh")
    (client / "m.toml").write_text(BVH_MAPPING)  # --mapping m.toml, relative to the client's cwd
    (src / "asf").mkdir()
    shutil.copyfile(cmu_dir / "09.asf", src / "asf" / "09.asf")
    (src / "rigs").mkdir()
    shutil.copyfile(cmu_dir / "09_06.amc", src / "rigs" / "walk.amc")  # no companion: the settings name it
    (src / "rigs" / "kaihara.toml").write_text('skeleton = "../asf/09.asf"\nmapping = "arms.toml"\n')
    (src / "rigs" / "arms.toml").write_text(ASF_MAPPING)

    from distributed import Client

    with Client(address, timeout=30) as c:  # the workers really cannot see the client's files
        seen = c.run(os.listdir, str(client))
    assert len(seen) == 2 and all(listing == [] for listing in seen.values()), seen
    assert sorted(os.listdir(client)) == ["m.toml", "src"]

    run = run_cli("archive", "src", "out", "--scheduler", address, "--scene", "thumbnail", "--mapping", "m.toml",
                  cwd=client, timeout=600)
    assert run.returncode == 0, run.stderr
    man = {r["source"]: r for r in map(json.loads, (client / "out" / "manifest.jsonl").read_text().splitlines())}
    assert sorted(man) == ["bvh/02_01.bvh", "rigs/walk.amc"]
    for rec in man.values():
        assert rec["status"] == "ok", rec
        assert int(rec["worker"].rsplit(":", 1)[1]) in pids  # rendered by the blind workers
        assert all((client / "out" / p).is_file() for p in rec["outputs"].values())
    assert man["rigs/walk.amc"]["skeleton"] == "asf/09.asf"
    assert man["rigs/walk.amc"]["options"]["mapping"] == "rigs/arms.toml"

    bvh = src / "bvh" / "02_01.bvh"
    with_map = kk.analyze_file(bvh, mapping=client / "m.toml").selection.keyframes
    assert man["bvh/02_01.bvh"]["keyframes"] == [int(k) for k in with_map]
    assert man["bvh/02_01.bvh"]["keyframes"] != [int(k) for k in kk.analyze_file(bvh).selection.keyframes]
    amc, asf = src / "rigs" / "walk.amc", src / "asf" / "09.asf"
    with_map = kk.analyze_file(amc, asf, mapping=src / "rigs" / "arms.toml").selection.keyframes
    assert man["rigs/walk.amc"]["keyframes"] == [int(k) for k in with_map]
    assert man["rigs/walk.amc"]["keyframes"] != [int(k) for k in kk.analyze_file(amc, asf).selection.keyframes]
    side = json.loads((client / "out" / man["rigs/walk.amc"]["outputs"]["json"]).read_text())
    assert side["archive"]["options"]["mapping"] == "rigs/arms.toml"  # a name, not a path to open
