"""Campaigns: thousands of nonlinear runs of a certified controller, on a Dask cluster.

    spec       the campaign TOML, the certificate it samples, its chunks (usample draws)
    runner     chunks as Dask tasks (one C++ batch call each), Parquet per chunk, resume
    results    the results directory: campaign.json and chunk files with digests, checked on reading
    verdict    the Monte Carlo verdict against a certificate (verified as the gate verifies it)
    evidence   a finished campaign as a certificate's nonlinear evidence (claims.evidence)
    stability  the stability map: nonlinear limit of R per mass beside the μ boundary
    mu_split   qcar mu --scheduler: mass sub-ranges as Dask tasks

Names load lazily, so that `qcar mu` does not import Dask and pyarrow unless it uses them.
"""
from qcar.io.lazy import lazy_exports

_PUBLIC = {
    "Campaign": "spec", "CampaignError": "spec", "Chunk": "spec", "load": "spec", "from_dict": "spec",
    "chunks": "spec", "build_roads": "spec", "sample_params": "spec", "certificate_facts": "spec",
    "connect": "runner", "run": "runner", "run_chunk": "runner", "read_results": "results",
    "read_campaign": "results", "CampaignIncomplete": "runner", "verify_certificate": "spec",
    "evidence_claims": "evidence",
}
__all__ = sorted(_PUBLIC)


__getattr__ = lazy_exports(__name__, _PUBLIC)
