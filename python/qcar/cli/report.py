"""``qcar report``: one self-contained HTML page of certificates, campaigns, HIL runs, synthesised
controllers and stability maps.

    qcar report PATH... [--out report.html] [--rig TOML] [--trust KEY.pub]...
"""
from __future__ import annotations

from qcar.cli.main import UsageError

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help="a certificate JSON, a campaign results directory, a HIL run's --log-dir, a "
                             "synthesised controller TOML or a stability map JSON (the kind is read from the "
                             "contents); one section each, in this order")
    parser.add_argument("--out", default="report.html", metavar="HTML",
                        help="the page to write (report.html): one file, plotly.js inside, nothing fetched "
                             "when it is opened")
    parser.add_argument("--rig", metavar="TOML", help="the rig a certificate names, when it is not the built-in "
                                                      "test rig nor the file it names")
    parser.add_argument("--trust", action="append", default=[], metavar="KEY.pub",
                        help="a public key a campaign's certificate is verified with, as qcar campaign report "
                             "does (repeatable; default the rig gate file's trusted_keys); without one the "
                             "campaign section shows its cases and says why there is no verdict")


def run(args) -> int:
    from qcar import report
    from qcar.cli import options
    from qcar.io.outfiles import check_not_input, check_output

    if args.rig is not None:
        options.load_rig(args.rig)          # a rig file that cannot be read is an error, not "no rig"
    out = check_output(args.out, "--out")
    check_not_input(out, "--out", *args.paths)
    if out.suffix.lower() not in (".html", ".htm"):
        raise UsageError(f"--out {out}: the report is HTML; name it .html")
    sections = report.build(args.paths, rig=args.rig, trust=tuple(args.trust))
    report.write(sections, out)
    for s in sections:
        print(f"  {s.kind:<13} {s.path}: {s.verdict}")
    print(f"qcar report: wrote {out} ({len(sections)} section{'s' if len(sections) != 1 else ''}, "
          f"{out.stat().st_size / 1e6:.1f} MB)")
    return 0
