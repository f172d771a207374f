"""Offscreen rendering needs its GL backend chosen before mujoco is first imported by any test module;
the 3-node Ray test cluster that the cluster tests of several modules use (one per module)."""
import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A head and two worker nodes of one CPU each (``ray.cluster_utils.Cluster``), ``ray.init`` connected;
    their workers import this checkout (tests.plugins) and see the resumable test method's marker file.
    Yields (cluster, worker nodes, marker path)."""
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    mark = tmp_path_factory.mktemp("ray-mark") / "mark"
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "LOCOBENCH_TEST_MARK")}
    os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([saved["PYTHONPATH"]] if saved["PYTHONPATH"] else []))
    os.environ["LOCOBENCH_TEST_MARK"] = str(mark)
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    workers = [c.add_node(num_cpus=1) for _ in range(2)]
    ray.init(address=c.address, log_to_driver=False)
    c.wait_for_nodes()
    try:
        yield c, workers, mark
    finally:
        ray.shutdown()
        c.shutdown()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
