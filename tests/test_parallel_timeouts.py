"""A local dask cluster waits patiently on a starved machine, and a user's own setting wins."""
import dask
import distributed  # noqa: F401  - its defaults in dask.config

from nyud.parallel import PATIENT_LOCAL_TIMEOUTS, dask_client

KEYS = tuple(PATIENT_LOCAL_TIMEOUTS)


def _worker_config() -> dict:
    return {key: str(dask.config.get(key)) for key in KEYS}


def test_local_cluster_workers_and_scheduler_get_the_patient_timeouts():
    before = {key: str(dask.config.get(key)) for key in KEYS}
    assert before == {"distributed.comm.timeouts.connect": "30s", "distributed.comm.timeouts.tcp": "30s",
                      "distributed.scheduler.worker-ttl": "5 minutes"}
    with dask_client(1) as client:
        (seen,) = client.run(_worker_config).values()
        in_scheduler = client.run_on_scheduler(_worker_config)
    assert seen == PATIENT_LOCAL_TIMEOUTS
    assert in_scheduler == PATIENT_LOCAL_TIMEOUTS
    # the caller's configuration is as it was once the cluster is gone
    assert {key: str(dask.config.get(key)) for key in KEYS} == before


def test_a_timeout_the_user_set_is_kept():
    with dask.config.set({"distributed.comm.timeouts.connect": "45s"}):
        with dask_client(1) as client:
            (seen,) = client.run(_worker_config).values()
    assert seen["distributed.comm.timeouts.connect"] == "45s"
    assert seen["distributed.comm.timeouts.tcp"] == "600s"
