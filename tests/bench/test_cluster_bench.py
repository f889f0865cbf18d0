"""The cluster benchmark (bench/campaign_cluster.py): ``python -m bench --only cluster`` on one
worker fills its table with identical results. Never a timing."""

from __future__ import annotations

import importlib.util

import pytest

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("distributed") is None, reason="needs the cluster extra"
)


def test_the_cluster_section_flies_the_pool_results_on_a_cluster(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import bench.campaign_cluster as bcc
    from bench.__main__ import main

    results: list[bcc.ClusterBench] = []
    run = bcc.run_cluster_bench

    def one_worker(runs: int) -> bcc.ClusterBench:
        results.append(run(runs, workers=(1,)))
        return results[-1]

    monkeypatch.setattr(bcc, "run_cluster_bench", one_worker)
    assert main(["--only", "cluster", "--cluster-runs", "2"]) == 0
    assert "6. Campaign on a Dask cluster (2 draws" in capsys.readouterr().out
    (result,) = results
    assert [p.workers for p in result.points] == [1]
    assert result.points[0].identical and result.points[0].cluster.jobs == 1
    assert result.noop_ms > 0 and result.draw_median_s > 0
    assert bcc.cluster_table(result).row_count == 1
