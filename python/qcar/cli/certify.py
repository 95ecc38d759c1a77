"""``qcar certify``: a signed μ certificate for the HIL gate.

    qcar keygen --out lab            # lab.key (private, 0600) and lab.pub
    qcar certify --controller velocity:-3000 --key lab.key --out cert.json [analysis options]
    qcar certify --controller CTRL.toml --key lab.key --out cert.json [analysis options]
    qcar certify ... --evidence RESULTS [--evidence-campaign CAMPAIGN.toml]
    qcar hil ... --certificate cert.json --trust lab.pub

The certificate binds what the analysis assumed (qcar.certificate): the rig's parameters, the
controller exactly (the gain, or the digest of the state-space controller as loaded), --Ts and
the loop model (velocity feedback: the paper's 1.5 Ts Padé delay; a state-space file: the
sampled-data loop at its Ts), the uncertainty, and the run's safety limits
(--watchdog-cycles, --sensor-loss-cycles, --ramp-rate, with qcar hil's defaults), so a run that
differs in any of them is refused by the gate.

The uncertainty a synthesised controller file records in its ``[provenance]`` (mass_range,
param_unc, input_unc, lfr, friction) is the default of the options not given; what was certified is
printed. Before the analysis runs, the uncertainty is checked against the rig's gate
(RIG.gate.toml next to --rig, or the default gate) with the gate's own code: an uncertainty the
gate would refuse is not analysed or signed, and the message names the gate's setting. The
friction model is part of it: the default gate requires the screening, so ``--friction off`` is
signed only for a rig whose gate file says ``[minimum] friction = "none"``.

``--evidence RESULTS`` attaches a finished campaign of the same controller on the nonlinear rig
(qcar campaign run, over exactly the uncertainty certified) as the certificate's nonlinear
evidence, signed with the claims; with ``--evidence-campaign CAMPAIGN.toml`` certify runs that
campaign into RESULTS first (its roads, [run] and sample counts; the controller and the uncertain
set are the certification's). Evidence the gate would refuse (another controller, rig or set, a
run that did not settle or decay) is refused before the analysis.
"""
from __future__ import annotations

import math

from qcar.cli import options
from qcar.cli.main import UsageError
from qcar.uncertainty.spec import FRICTION_CLAIMS

__all__ = ["add_arguments", "run"]

# option (argparse dest) -> the [provenance] entry of a synthesised controller file
_PROVENANCE = {"mass": "mass_range", "param_unc": "param_unc", "input_unc": "input_unc", "lfr": "lfr",
               "friction": "friction"}
_DEFAULTS = {"param_unc": 0.0, "input_unc": 0.05, "lfr": "reduced", "order": 2, "friction": "on"}
# [provenance] friction (the model's name, as in the claims) -> --friction
_FRICTION = {FRICTION_CLAIMS[False]: "off", FRICTION_CLAIMS[True]: "on"}


def add_arguments(parser) -> None:
    a = parser.add_argument
    a("--controller", required=True, metavar="SPEC",
      help="velocity:R (N s/m) or a state-space controller file CTRL.toml (a synthesised file's "
           "[provenance] gives the defaults of --mass, --param-unc, --input-unc, --lfr, --friction)")
    a("--key", required=True, metavar="FILE", help="Ed25519 private key (qcar keygen) to sign with")
    a("--out", required=True, metavar="JSON", help="certificate file to write")
    a("--Ts", type=float, default=1e-3, metavar="S",
      help="sample time of the loop the analysis assumes; a state-space file's Ts must equal it "
           "(1e-3)")
    a("--valid-days", type=float, default=365.0, metavar="DAYS",
      help="the certificate's claims.valid_until, days from now (365)")
    options.add_safety_limits(parser, same_as_hil=True)
    options.add_mu_analysis(parser)
    _add_evidence_arguments(parser)
    # None: not given (the controller file's [provenance], else the usual default)
    parser.set_defaults(**{name: None for name in _DEFAULTS})


def _add_evidence_arguments(parser) -> None:
    parser.add_argument("--evidence", metavar="RESULTS",
                        help="attach the nonlinear evidence of this finished campaign results directory (qcar "
                             "campaign run of the same controller over the same uncertainty)")
    parser.add_argument("--evidence-campaign", metavar="CAMPAIGN.toml",
                        help="run this campaign (its roads, [run], samples) over the certified set into --evidence "
                             "first, then attach it")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="worker processes for --evidence-campaign (2)")


# the entries of an --evidence-campaign file that the certification gives (controller, uncertain set)
_GIVEN_BY_CERTIFY = {"": ("certificate", "controllers", "masses"), "struts": ("param_unc", "input_unc", "lfr")}


def _run_evidence_campaign(args, ctrl, spec) -> None:
    """--evidence-campaign: the campaign over the certified set, run (or resumed) into --evidence."""
    from pathlib import Path

    import tomllib

    from qcar import campaign
    from qcar.io.infiles import CAMPAIGN, read_text

    path = Path(args.evidence_campaign)
    try:
        data = tomllib.loads(read_text(path, CAMPAIGN, option="--evidence-campaign", error=UsageError))
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"--evidence-campaign {path}: not a readable TOML file ({exc})") from None
    for table in ("struts", "masses"):
        if not isinstance(data.get(table, {}), dict):
            raise UsageError(f"--evidence-campaign {path}: [{table}] must be a table")
    for table, names in _GIVEN_BY_CERTIFY.items():
        given = [n for n in names if n in (data.get(table, {}) if table else data)]
        if given:
            raise UsageError(f"--evidence-campaign {path}: {', '.join(given)}: given by the certification "
                             "(its controller and uncertain set); remove them")
    if isinstance(data.get("rig"), str):
        raise UsageError(f"--evidence-campaign {path}: rig: the certification's (--rig); remove it")
    data.update(rig=str(Path(args.rig).resolve()) if args.rig else None, controllers=[ctrl.spec],
                masses={"range": list(spec.m_range)})
    data["struts"] = {**data.get("struts", {}), "param_unc": spec.eta_c, "input_unc": spec.input_unc,
                      "lfr": spec.lfr}
    if data["rig"] is None:
        del data["rig"]
    camp = campaign.from_dict(data, where=str(path), default_name=path.stem)
    try:
        res = campaign.run(camp, args.evidence, workers=args.workers, resume=True)
    except campaign.CampaignIncomplete as e:
        raise UsageError(f"--evidence-campaign: {e}; run the same command again to continue") from None
    print(f"qcar certify: evidence campaign {camp.name}: {res['cases']} runs, in {args.evidence}")


def _evidence(args, ctrl, spec):
    """claims.evidence of --evidence (after running --evidence-campaign), or None."""
    if args.evidence_campaign and not args.evidence:
        raise UsageError("--evidence-campaign needs --evidence RESULTS (where its results go)")
    if not args.evidence:
        return None
    from qcar import campaign

    if args.evidence_campaign:
        _run_evidence_campaign(args, ctrl, spec)
    try:
        return campaign.evidence_claims(args.evidence, ctrl)
    except campaign.CampaignError as exc:
        raise UsageError(f"--evidence: {exc}") from None


def _evidence_line(claims) -> str:
    ev = claims.get("evidence")
    if ev is None:
        return ""
    v = ev["verdicts"]
    return (f"; nonlinear evidence: {ev['runs']} runs ({ev['sampling']['corners']} corners, {ev['sampling']['samples']} "
            f"samples{', input sampled' if ev['sampling']['input'] else ''}, {len(ev['roads'])} roads, bumps up to {ev['max_bump_m']:g} m): {v['settled']} settled, "
            f"{v['decaying']} decaying, no limit cycle")


def _controller(text):
    """The controller to certify: velocity feedback or a state-space file that loads."""
    import qcar

    try:
        ctrl = qcar.controllers.parse_controller_spec(text)
    except ValueError as exc:                   # ControllerError: missing file, bad TOML or matrix
        raise UsageError(f"--controller {text}: cannot be loaded: {exc}") from None
    if isinstance(ctrl, qcar.controllers.Passive):
        raise UsageError(f"--controller {text!r}: the passive rig needs no certificate")
    return ctrl


def _provenance(ctrl) -> dict:
    """The [provenance] table of a state-space controller file ({} for none)."""
    import qcar
    from qcar.io.infiles import CONTROLLER
    from qcar.plant.params import load_toml

    if not isinstance(ctrl, qcar.controllers.DiscreteStateSpace) or not ctrl.source:
        return {}
    prov = load_toml(ctrl.source, CONTROLLER, UsageError).get("provenance", {})
    if not isinstance(prov, dict):
        raise UsageError(f"--controller {ctrl.source}: provenance = {prov!r}: must be a [provenance] table")
    return prov


def _fill_from_provenance(args, ctrl) -> list[str]:
    """The options not given, from the controller file's [provenance] (else the defaults); the
    names of the entries taken."""
    prov, taken = _provenance(ctrl), []
    for dest, entry in _PROVENANCE.items():
        if getattr(args, dest) is not None or entry not in prov:
            continue
        value, where = prov[entry], f"--controller {ctrl.source}: [provenance] {entry} = {prov[entry]!r}"
        if dest == "mass":
            if not (isinstance(value, list) and len(value) == 2
                    and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
                raise UsageError(f"{where}: must be [lo, hi] in kg")
            value = f"{float(value[0])!r}:{float(value[1])!r}"
        elif dest == "lfr":
            if value not in ("paper", "reduced"):
                raise UsageError(f"{where}: allowed 'paper', 'reduced'")
        elif dest == "friction":
            if value not in _FRICTION:
                raise UsageError(f"{where}: allowed {', '.join(map(repr, _FRICTION))}")
            value = _FRICTION[value]
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UsageError(f"{where}: must be a number")
        setattr(args, dest, value)
        taken.append(entry)
    for dest, value in _DEFAULTS.items():
        if getattr(args, dest) is None:
            setattr(args, dest, value)
    return taken


def _uncertainty_line(spec, ctrl, taken) -> str:
    lo, hi = spec.m_range
    text = (f"m_C in [{lo:g}, {hi:g}] kg, param_unc {spec.eta_c:g}, input_unc {spec.input_unc:g}, "
            f"{spec.lfr} LFR" + (f" (order {spec.order})" if spec.lfr == "paper" else "")
            + f", friction {spec.friction_name()}")
    if taken:
        text += f" ({', '.join(taken)} from {ctrl.source}'s [provenance])"
    return text


def _policy(args, p):
    """The rig's gate policy (RIG.gate.toml next to --rig, or the default gate)."""
    from qcar import certificate

    try:
        return certificate.Policy.for_rig(p, args.rig)
    except certificate.CertificateError as exc:
        raise UsageError(f"the rig's gate (RIG.gate.toml): {exc}") from None


def run(args) -> int:
    """μ analysis of the controller on the rig, written as a signed certificate."""
    import qcar
    from qcar import certificate
    from qcar.io.outfiles import check_output

    p = options.load_rig(args.rig)
    ctrl = _controller(args.controller)
    out_path = check_output(args.out, "--out")
    if not (math.isfinite(args.Ts) and 1e-6 <= args.Ts <= 1.0):
        raise UsageError(f"--Ts {args.Ts!r}: must be in [1e-06, 1] s")
    if not (math.isfinite(args.valid_days) and 0 < args.valid_days <= certificate.MAX_VALID_DAYS):
        raise UsageError(f"--valid-days {args.valid_days!r}: must be in (0, "
                         f"{certificate.MAX_VALID_DAYS:g}] days")
    try:
        if isinstance(ctrl, qcar.controllers.DiscreteStateSpace):
            ctrl.check_sample_time(args.Ts)
    except qcar.controllers.ControllerError:
        raise UsageError(f"--controller {args.controller}: its sample time Ts = {ctrl.Ts!r} s differs "
                         f"from --Ts {args.Ts!r} s; certify it with --Ts {ctrl.Ts!r} (and run qcar "
                         f"hil with the same --Ts)") from None
    options.check_freqs(args.freqs, certificate.MAX_FREQS)
    taken = _fill_from_provenance(args, ctrl)
    spec = options.uncertainty_spec(args, p)
    try:
        qcar.uncertainty.check_friction_test(spec, ctrl)
    except ValueError as exc:
        raise UsageError(f"--friction absstab --controller {args.controller}: {exc}") from None
    limits = options.safety_limits(args)
    policy = _policy(args, p)
    try:
        key = certificate.load_private_key(args.key)
    except certificate.CertificateError as exc:
        raise UsageError(f"--key: {exc}") from None
    unc = _uncertainty_line(spec, ctrl, taken)
    evidence = _evidence(args, ctrl, spec)
    try:
        cert = certificate.certify(p, args.rig or "built-in test rig (qcar.Params.testrig())", ctrl, spec,
                                   args.Ts, args.freqs, limits, key, valid_days=args.valid_days, policy=policy,
                                   evidence=evidence)
    except certificate.CertificateError as exc:
        raise UsageError(f"{ctrl.spec} over {unc}: {exc}; nothing signed") from None
    claims = cert["claims"]
    why = certificate.refusals(claims, policy)          # the gate's own code, as qcar hil runs it
    if why and claims["result"]["robustly_stable"]:     # (a verdict of μ >= 1 is written: evidence)
        raise UsageError(f"{ctrl.spec} over {unc}: this rig's gate would refuse the certificate: "
                         f"{'; '.join(why)}; nothing written")
    certificate.save(cert, out_path)
    mu = claims["result"]["mu_upper_peak"]
    proof = claims["proof"]
    proved = "" if proof is None else f" (proof: {proof['n_intervals']} frequency intervals covering the whole axis)"
    verdict = (f"this rig's gate ({policy.source}) accepts it (qcar hil --trust the signer's .pub)" if not why
               else f"this rig's gate ({policy.source}) will NOT accept it: {'; '.join(why)}")
    print(f"qcar certify: {ctrl.spec} at Ts {args.Ts:g} s over {unc}: mu upper peak "
          f"{'inf' if mu is None else f'{mu:.4f}'}{proved}{_evidence_line(claims)} -> {verdict}; signed by key "
          f"{cert['signature']['key_id']}, valid until {claims['valid_until']}; wrote {out_path}")
    for line in policy.weakened:
        print(f"qcar certify: WARNING: this rig's gate asks less than the default gate: {line}")
    return 0
