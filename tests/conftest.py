import os

# Tests run on 2 cores: keep torch and Ray from starting more threads than that.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("RAY_DEDUP_LOGS", "0")
# A Ray instance of the suite's own (and of each subprocess's), never a cluster that
# `ray start` left running on this machine (a study's, say): ray.init() would join
# it, and the suite's num_cpus would be refused.
os.environ.setdefault("RAY_ADDRESS", "local")

import pytest  # noqa: E402
import ray  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def ray_session():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    yield
    ray.shutdown()
