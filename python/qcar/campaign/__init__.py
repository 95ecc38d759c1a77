"""Campaigns: thousands of nonlinear runs of a certified controller, on a Dask cluster.

    spec      the campaign TOML, the certificate it samples, its chunks (usample draws)
    run       chunks as Dask tasks (one C++ batch call each), Parquet per chunk, resume
    verdict   the Monte Carlo verdict against a certificate
    stability the stability map: nonlinear limit of R per mass beside the μ boundary
"""
from qcar.campaign.run import connect, read_campaign, read_results, run, run_chunk
from qcar.campaign.spec import Campaign, CampaignError, Chunk, build_roads, certificate_facts, chunks, from_dict, load, sample_params

__all__ = ["Campaign", "CampaignError", "Chunk", "load", "from_dict", "chunks", "build_roads", "sample_params",
           "certificate_facts", "connect", "run", "run_chunk", "read_results", "read_campaign"]
