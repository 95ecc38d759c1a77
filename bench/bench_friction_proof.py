"""What storing the covered friction test's proof in a certificate saves: ``certify`` of velocity
feedback with ``--friction absstab`` and the verification alone (what the HIL gate runs), with the
proof stored (checked by check_covered, no LMI) against without it (certify's pre-sign
verification and the gate run the test again, as for a certificate that does not carry it).
The two are alternated ``--reps`` times in one process; medians, ratios and the proof's size.

    .venv/bin/python bench/bench_friction_proof.py                       # R = -3000, 104.5:105.5 kg
    .venv/bin/python bench/bench_friction_proof.py --mass 45:125 --reps 2
"""
from __future__ import annotations

import argparse
import copy
import json
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gain", type=float, default=-3000.0, help="velocity feedback R [N s/m] (-3000)")
    ap.add_argument("--mass", default="104.5:105.5", help="payload range LO:HI [kg] (104.5:105.5)")
    ap.add_argument("--input-unc", type=float, default=0.05, help="input uncertainty (0.05)")
    ap.add_argument("--freqs", type=int, default=20, help="the mu analysis's frequencies (20)")
    ap.add_argument("--reps", type=int, default=3, help="alternated before/after repetitions (3)")
    args = ap.parse_args()

    from qcar import certificate
    from qcar import uncertainty as U
    from qcar.certificate import produce
    from qcar.certificate import proof as P
    from qcar.plant.params import Params
    from qcar.plant.run import SafetyLimits

    p = Params.testrig()
    lo, hi = (float(m) for m in args.mass.split(":"))
    spec = U.UncertaintySpec(m_range=(lo, hi), eta_c=0.0, eta_d=0.0, input_unc=args.input_unc, friction=True,
                             friction_test="zames-falb-covered")
    with tempfile.TemporaryDirectory() as d:
        certificate.keygen(Path(d) / "k.key", Path(d) / "k.pub")
        key = certificate.load_private_key(Path(d) / "k.key")
    real = produce.analyse

    def without_friction_proof(*a, **kw):
        result, proof = real(*a, **kw)
        if proof is not None:
            proof.pop("friction", None)
        return result, proof

    def timed(fn):
        P._VERIFIED.clear()
        t = time.perf_counter()
        out = fn()
        return time.perf_counter() - t, out

    times = {k: [] for k in ("certify before", "certify after", "verify before", "verify after")}
    cert = None
    for i in range(args.reps):
        for which in (("before", "after") if i % 2 == 0 else ("after", "before")):
            produce.analyse = without_friction_proof if which == "before" else real
            s, c = timed(lambda: certificate.certify(p, "testrig", args.gain, spec, 1e-3, args.freqs,
                                                     SafetyLimits(), key))
            times[f"certify {which}"].append(s)
            print(f"certify {which}: {s:.1f} s", flush=True)
            cert = c if which == "after" else cert
    produce.analyse = real
    fp = cert["claims"]["proof"].get("friction")
    if fp is None:
        raise SystemExit(f"R = {args.gain:g} over {args.mass} kg is not certified with --friction absstab")
    old = copy.deepcopy(cert["claims"])
    del old["proof"]["friction"]
    for i in range(args.reps):
        for which, claims in ((("before", old), ("after", cert["claims"])) if i % 2 == 0 else
                              (("after", cert["claims"]), ("before", old))):
            s, _ = timed(lambda: certificate.verify_proof(claims, p))
            times[f"verify {which}"].append(s)
            print(f"verify {which}: {s:.2f} s", flush=True)
    med = {k: statistics.median(v) for k, v in times.items()}
    size = len(json.dumps(cert, indent=2)) + 1
    print(f"R = {args.gain:g}, {args.mass} kg, {args.reps} alternated runs, medians: certify "
          f"{med['certify before']:.1f} s -> {med['certify after']:.1f} s "
          f"({med['certify before'] / med['certify after']:.2f}x), verify {med['verify before']:.2f} s -> "
          f"{med['verify after']:.2f} s ({med['verify before'] / med['verify after']:.1f}x)")
    print(f"certificate {size / 1e6:.2f} MB, of it proof.friction {len(json.dumps(fp, indent=2)) / 1e6:.2f} MB: "
          f"frequency condition {fp['frequency_condition']['n_intervals']} intervals "
          f"({fp['frequency_condition']['rows']}x{fp['frequency_condition']['cols']}), stability "
          f"{fp['stability']['n_intervals']} ({fp['stability']['rows']}x{fp['stability']['cols']})")


if __name__ == "__main__":
    main()
