"""Running a campaign on Dask: one task per chunk (one C++ batch call), one Parquet file per chunk.

    RESULTS/campaign.json          the campaign (what --resume checks) and its size
    RESULTS/chunks/chunk-000012.parquet   one row per case of chunk 12, written when it arrives

The client writes each chunk as its future completes (atomically: temp file + rename, with the
digests of :mod:`qcar.campaign.results`), so a chunk on disk is complete, an interrupted campaign
resumes from the files (``resume=True``: only chunks whose digests check out count), and a worker
killed mid-campaign loses nothing that was written; Dask re-runs the chunks it held. When no
worker is left, or the client is interrupted, the run stops with :class:`CampaignIncomplete`
saying how many chunks are saved.
"""
from __future__ import annotations

import contextlib
import logging
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from qcar.campaign import results
from qcar.campaign.results import chunk_path, read_campaign, read_results
from qcar.campaign.spec import Campaign, CampaignError, Chunk, build_roads, chunks, sample_params, verify_certificate
from qcar.io.outfiles import atomic_path

__all__ = ["connect", "run", "run_chunk", "read_results", "read_campaign", "chunk_path", "METRICS",
           "VERDICT_FIGURES", "CampaignIncomplete", "max_workers", "CONNECT_TIMEOUT"]

CONNECT_TIMEOUT = 10.0    # [s] to reach a tcp:// scheduler and hear it answer as one
WORKERS_PER_CORE = 4      # --scheduler local: more worker processes than this per core only queue
FDS_PER_WORKER = 16       # file descriptors the client's process holds per local worker (nanny, comms)


class CampaignIncomplete(RuntimeError):
    """The campaign stopped before every chunk ran (no worker left, or interrupted); the chunks
    saved so far count, and ``--resume`` continues."""

    def __init__(self, why: str, saved: int, total: int, interrupted: bool = False):
        self.why, self.saved, self.total, self.interrupted = why, saved, total, interrupted
        super().__init__(f"{why}: {saved} of {total} chunks saved")

METRICS = ("rms_acc", "rms_z_C", "rms_travel", "rms_tyre", "max_abs_F_act", "t_end")
# the run verdict's figures (qcar._plant.SimRecord.TABLE), beside its kind ("verdict")
VERDICT_FIGURES = ("decay_rate", "cycle_amplitude", "cycle_force", "cycle_frequency")


def run_chunk(p, chunk: Chunk, controllers, roads, camp: Campaign) -> pa.Table:
    """The cases of one chunk (controllers x roads at one sample), as a table: one C++ batch
    call, single-threaded (the Dask worker's threads are the parallelism)."""
    from qcar.plant.simulation import simulate_batch

    ps = sample_params(p, chunk.m_C, chunk.c_C0, chunk.d_C0)
    run_ctrls = [_with_input_gain(c, chunk.input_gain) for c in controllers]
    batch = simulate_batch(ps, [chunk.m_C], run_ctrls, [r for _, _, r in roads], t_end=camp.duration,
                           Ts=camp.Ts, dt=camp.dt, solver=camp.solver, seed=camp.noise_seed, threads=1,
                           progress=None, settle=camp.settle)
    n = len(batch)
    per = len(roads)
    cols = {"case_id": chunk.index * n + np.arange(n), "chunk": np.full(n, chunk.index),
            "corner": np.full(n, chunk.corner)}
    for k in ("delta_TP", "delta_c", "delta_d"):
        cols[k] = np.full(n, chunk.deltas[k])
    for k in ("m_C", "c_C0", "d_C0", "c_bar", "d_bar", "delta_in", "input_gain"):
        cols[k] = np.full(n, getattr(chunk, k))
    named = {r.spec: c.spec for r, c in zip(run_ctrls, controllers)}   # a case is named by the controller it tests
    cols["controller"] = np.array([named.get(c, c) for c in batch["controller"].astype(str)])
    cols["road"] = batch["road"].astype(str)
    cols["road_spec"] = np.array([roads[i % per][0] for i in range(n)])
    cols["road_seed"] = pa.array([roads[i % per][1] for i in range(n)], type=pa.int64())
    cols["stable"] = batch["stable"].astype(bool)
    cols["ended"] = batch["ended"].astype(str)
    cols["reason"] = batch["reason"].astype(str)
    cols["verdict"] = batch["verdict"].astype(str)
    for k in METRICS + VERDICT_FIGURES:
        cols[k] = batch[k].astype(float)
    return pa.table(cols)


def _with_input_gain(ctrl, gain: float):
    """The controller whose every command is ``gain`` times ``ctrl``'s (velocity feedback: the gain
    scaled; the passive rig commands nothing); ``gain`` 1: ``ctrl`` itself."""
    from qcar.plant.controllers import VelocityFeedback

    if gain == 1.0 or not isinstance(ctrl, VelocityFeedback):   # (the campaign file allows no other kind)
        return ctrl
    return VelocityFeedback(ctrl.R * gain)


def max_workers() -> int:
    """The most worker processes --scheduler local starts: WORKERS_PER_CORE per core, and no more
    than the process's file-descriptor limit leaves room for."""
    import resource

    soft = resource.getrlimit(resource.RLIMIT_NOFILE)[0]
    by_fds = (soft - 64) // FDS_PER_WORKER if soft != resource.RLIM_INFINITY else 10**6
    return max(1, min(WORKERS_PER_CORE * (os.cpu_count() or 1), by_fds))


def _check_workers(workers) -> int:
    hi = max_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= hi:
        raise CampaignError(f"--workers {workers!r}: allowed 1..{hi} on this machine ({WORKERS_PER_CORE} per "
                            f"core, within the open-file limit)")
    return workers


def _probe(scheduler: str, timeout: float) -> None:
    """Connect to a tcp:// scheduler and complete Dask's handshake within ``timeout`` s: a port
    where something else listens (an HTTP server) would otherwise keep the client waiting."""
    import asyncio

    from distributed.comm import connect as comm_connect

    async def handshake():
        comm = await comm_connect(scheduler, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(handshake(), timeout))
    except (OSError, asyncio.TimeoutError) as e:
        raise CampaignError(f"--scheduler {scheduler}: no Dask scheduler answered within {timeout:g} s "
                            f"({type(e).__name__}: {str(e) or 'timed out'})") from None
    except Exception as e:                       # garbage from a server that is not Dask's
        raise CampaignError(f"--scheduler {scheduler}: not a Dask scheduler ({type(e).__name__}: {e})") from None
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        raise CampaignError(f"--scheduler {scheduler}: what answers there is not a Dask scheduler")


@contextlib.contextmanager
def connect(scheduler: str = "local", workers: int = 2, threads_per_worker: int = 1):
    """A dask.distributed Client: 'local' starts a LocalCluster of worker processes on 127.0.0.1
    (dashboard on a free port), 'tcp://HOST:PORT' joins a running scheduler."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler == "local":
        _check_workers(workers)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=threads_per_worker, processes=True,
                               host="127.0.0.1", dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
        with cluster, Client(cluster) as client:
            yield client
    elif scheduler.startswith("tcp://") and len(scheduler) > len("tcp://"):
        _probe(scheduler, CONNECT_TIMEOUT)
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT:g}s")
        except (OSError, socket.gaierror) as e:
            raise CampaignError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({e})") from None
        with client:
            yield client
    else:
        raise CampaignError(f"--scheduler {scheduler!r}: use 'local' or tcp://HOST:PORT of a dask scheduler")


def _prepare(camp: Campaign, out: Path, resume: bool):
    """Checks the results directory (a resume must be of the same campaign) and returns the scan
    of its chunks (valid ones done, bad ones to set aside); writes nothing."""
    if (out / "campaign.json").exists() or (out / "campaign.json").is_symlink():
        old = read_campaign(out)
        if old["digest"] != camp.digest():
            raise CampaignError(f"{out}: holds results of a different campaign ({old['campaign'].get('name')!r},"
                                " another file or other values); use another directory")
        found = results.scan(out, old)
        if (found.valid or found.bad) and not resume:
            raise CampaignError(f"{out}: holds {len(found.valid)} finished chunks; use --resume to finish the "
                                "campaign or another directory")
        return found
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise CampaignError(f"{out}: exists and is not a campaign results directory")
    if not out.resolve().parent.is_dir():
        raise CampaignError(f"{out}: the directory {out.resolve().parent} does not exist")
    return results.ChunkScan()


def _set_aside(found) -> None:
    """Bad chunk files are renamed (``.rejected``), never counted; their chunks run again."""
    for path, why in found.bad:
        target = path.with_name(path.name + ".rejected")
        n = 1
        while target.exists() or target.is_symlink():
            target = path.with_name(f"{path.name}.rejected{n}")
            n += 1
        os.replace(path, target)
        print(f"qcar campaign: warning: {why}; set aside as {target.name}, its chunk runs again",
              file=sys.stderr)


def _write(out: Path, index: int, table: pa.Table, digest: str) -> None:
    with atomic_path(chunk_path(out, index), "chunk") as tmp:   # a chunk file is complete or absent
        pq.write_table(results.with_digest(table, digest, index), tmp)


def run(camp: Campaign, out, scheduler: str = "local", workers: int = 2, resume: bool = False,
        progress: bool = True, client=None, trust=()) -> dict:
    """Runs the chunks not yet on disk (on ``client``, or one from ``connect(scheduler, workers)``);
    returns counts and the wall time. Raises CampaignIncomplete if it stops before the end. A
    campaign of a certificate runs only if the certificate verifies (keys ``trust``) as the gate's."""
    out = Path(out)
    if camp.certificate:
        verify_certificate(camp, trust)
    all_chunks = chunks(camp, progress=progress)
    roads = build_roads(camp)
    per = len(camp.controllers) * len(roads)
    found = _prepare(camp, out, resume)
    results.warn_ignored(found)
    _set_aside(found)
    done = set(found.valid)
    todo = [c for c in all_chunks if c.index not in done]
    t0 = time.perf_counter()
    if todo:
        try:
            with (contextlib.nullcontext(client) if client is not None else connect(scheduler, workers)) as cl:
                results.write_meta(camp, out, len(all_chunks), per)
                if progress:
                    print(f"qcar campaign: {len(all_chunks) * per} cases in {len(all_chunks)} chunks, {len(done)} "
                          f"done; Dask dashboard {cl.dashboard_link}", file=sys.stderr, flush=True)
                _run_chunks(cl, camp, out, todo, roads, per, len(all_chunks), len(done), progress)
        except KeyboardInterrupt as e:     # before the first chunk came back (starting the cluster)
            _quiet_event_loop()
            raise CampaignIncomplete(f"interrupted{f' by {e}' if str(e) else ''}", len(done), len(all_chunks),
                                     interrupted=True) from None
    return {"cases": len(all_chunks) * per, "chunks": len(all_chunks), "chunks_before": len(done),
            "chunks_run": len(todo), "seconds": time.perf_counter() - t0}


def _quiet_event_loop() -> None:
    """After Ctrl-C: the wait it broke leaves its callback in Dask's event loop, which fails as the
    client closes, and tornado logs that failure with a traceback; it is the interrupt's own
    consequence, so not shown (the run says what was saved and how to continue). The level stays
    raised for the rest of the process: the command ends here."""
    logging.getLogger("tornado.application").setLevel(logging.CRITICAL)


def _dask_errors() -> tuple:
    """What a Dask future raises when the cluster, not the chunk, failed."""
    import asyncio
    import concurrent.futures

    from distributed.client import FutureCancelledError
    from distributed.comm.core import CommClosedError
    from distributed.scheduler import KilledWorker

    return (FutureCancelledError, KilledWorker, CommClosedError, asyncio.CancelledError,
            concurrent.futures.CancelledError, TimeoutError, OSError)


def _run_chunks(client, camp, out, todo, roads, per, n_chunks, n_done, progress) -> None:
    """Submits one task per chunk and writes each result as it arrives."""
    from distributed import as_completed
    from tqdm import tqdm

    from qcar.plant.controllers import parse_controller_spec

    p, ctrls = camp.params(), [parse_controller_spec(c) for c in camp.controllers]
    road_f = client.scatter(roads, broadcast=True, hash=False)
    digest = camp.digest()  # (serialises and hashes the whole campaign: once, not per chunk)
    index = {client.submit(run_chunk, p, c, ctrls, road_f, camp, key=f"qcar-chunk-{digest}-{c.index}",
                           pure=False): c.index for c in todo}
    saved = n_done
    errors = _dask_errors()
    with tqdm(total=n_chunks * per, initial=n_done * per, unit="case", file=sys.stderr,
              disable=None if progress else True) as bar:  # None: a bar only on a terminal
        try:
            for fut in as_completed(list(index)):
                table = fut.result()
                _write(out, index[fut], table, digest)
                saved += 1
                fut.release()
                bar.update(per)
        except KeyboardInterrupt as e:
            _quiet_event_loop()
            raise CampaignIncomplete(f"interrupted{f' by {e}' if str(e) else ''}", _saved(out, saved), n_chunks,
                                     interrupted=True) from None
        except errors as e:
            raise CampaignIncomplete(f"the Dask cluster failed ({type(e).__name__}: {e})", _saved(out, saved),
                                     n_chunks) from None


def _saved(out: Path, counted: int) -> int:
    """The valid chunks on disk (a signal may come between a chunk's rename and its count)."""
    try:
        return len(results.scan(out, read_campaign(out)).valid)
    except (CampaignError, OSError):
        return counted
