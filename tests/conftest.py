"""Offscreen rendering needs its GL backend chosen before mujoco is first imported by any test module;
the 3-node Ray test cluster that the cluster tests of several modules share (one per session)."""
import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]

#: The session's test cluster while modules that use it are still to run: (cluster, workers, mark, saved env).
_CLUSTER: dict = {}


def _last_cluster_module(session) -> str | None:
    """The node id of the last test module (in run order) with a selected test that uses ``cluster``."""
    users = [item.nodeid.split("::")[0] for item in session.items if "cluster" in getattr(item, "fixturenames", ())]
    return users[-1] if users else None


def _start_cluster(tmp_path_factory):
    import ray
    from ray.cluster_utils import Cluster

    mark = tmp_path_factory.mktemp("ray-mark") / "mark"
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "LOCOBENCH_TEST_MARK")}
    os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([saved["PYTHONPATH"]] if saved["PYTHONPATH"] else []))
    os.environ["LOCOBENCH_TEST_MARK"] = str(mark)
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    workers = [c.add_node(num_cpus=1) for _ in range(2)]
    ray.init(address=c.address, log_to_driver=False)
    c.wait_for_nodes()
    _CLUSTER.update(cluster=c, workers=workers, mark=mark, saved=saved)


def _stop_cluster():
    import ray

    c, saved = _CLUSTER["cluster"], _CLUSTER["saved"]
    _CLUSTER.clear()
    ray.shutdown()
    c.shutdown()
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="module")
def cluster(request, tmp_path_factory):
    """A head and two worker nodes of one CPU each (``ray.cluster_utils.Cluster``), ``ray.init`` connected;
    their workers import this checkout (tests.plugins) and see the resumable test method's marker file.
    Yields (cluster, worker nodes, marker path). Started by the first module that uses it and shut down
    after the last (a start costs ~15 s), so no other Ray instance may start in between; a worker node a
    test removed is replaced by a new one before the next module."""
    pytest.importorskip("ray")
    if not _CLUSTER:
        _start_cluster(tmp_path_factory)
    else:
        c, workers = _CLUSTER["cluster"], _CLUSTER["workers"]
        workers[:] = [w if w in c.worker_nodes else c.add_node(num_cpus=1) for w in workers]
        c.wait_for_nodes()
    try:
        yield _CLUSTER["cluster"], _CLUSTER["workers"], _CLUSTER["mark"]
    finally:
        if request.node.nodeid == _last_cluster_module(request.session) and _CLUSTER:
            _stop_cluster()


def pytest_sessionfinish(session, exitstatus):
    """A session cut short (``-x``, Ctrl-C) before the cluster's last module still shuts the cluster down."""
    if _CLUSTER:
        _stop_cluster()
