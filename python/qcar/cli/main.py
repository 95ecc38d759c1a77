"""The ``qcar`` command: one parser, one UsageError, one table of exit codes.

Each verb is a module of this package with ``HELP``, ``add_arguments(parser)`` and ``run(args)``:
it parses and prints, and the work is a library call. Only the verb being parsed is imported
(``qcar mu`` never loads the HIL runtime's python-can, ``qcar --help`` none of the verbs).
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import signal
import sys
import threading

__all__ = ["main", "build_parser", "UsageError", "VERBS", "EXIT_OK", "EXIT_CHECK_FAILED", "EXIT_USAGE",
           "EXIT_HIL_FAULT", "EXIT_HIL_DIVERGED", "EXIT_INTERRUPTED"]

# Exit codes (the README's table):
EXIT_OK = 0              # done
EXIT_CHECK_FAILED = 1    # a --check verdict failed ("NOT robustly stable", "not settled"), or a HIL run
#                          ended in an error; also a verb whose runtime is not installed
EXIT_USAGE = 2           # bad input: one line on stderr naming the problem, nothing written
EXIT_HIL_FAULT = 3       # qcar hil: the run ended in a fault (the drive ended disabled, zero force)
EXIT_HIL_DIVERGED = 4    # qcar hil: the plant left its valid range
EXIT_INTERRUPTED = 130   # Ctrl-C, SIGTERM or SIGHUP (every verb: a stop request, not a crash)
# (qcar hil keeps 3 and 4 apart from 1: a script tells a fault the supervisor caught from a
# divergence of the rig and from an error of the run; qcar.hil.EXIT_CODES maps the run's ending.)


class UsageError(ValueError):
    """Bad command-line input: one line on stderr, exit code 2, nothing written."""


# verb -> (module of this package, help, aliases); the order of ``qcar --help``
VERBS = {
    "trim": ("trim", "static equilibrium vs payload (phi0, F_S0, l_S0)", ()),
    "simulate": ("simulate", "nonlinear simulation (one case, or a parallel batch over masses x controllers x "
                             "roads)", ()),
    "demo": ("demo", "the main job: paper rig at 45 kg, passive vs R = -3000, its mu certificate and a HIL run "
                     "through the gate", ()),
    "certify": ("certify", "signed mu robust-stability certificate for a controller (the HIL gate)", ()),
    "keygen": ("keygen", "Ed25519 key pair for signing certificates (qcar certify --key)", ()),
    "hil": ("hil", "run the rig and a controller over a CAN bus (HIL-style)", ()),
    "compare": ("compare", "controllers x masses x roads on the nonlinear rig: RMS table, overlaid time plots, "
                           "RMS vs mass", ()),
    "mu": ("mu", "mu robust-stability analysis of a controller over a payload range", ()),
    "fit": ("fit", "one system-matrix entry's rational fit over the payload, drawn as the paper's Fig. 5",
            ("fig5",)),
    "log": ("log", "bus logs: decode a candump/ASC/BLF log into a signal table", ()),
    "campaign": ("campaign", "Monte Carlo campaigns of a certified controller on Dask, their verdict, the "
                             "stability map", ()),
    "fmu": ("fmu", "the rig as an FMI 2.0 co-simulation FMU (Simulink, OpenModelica, FMPy); a velocity-law "
                   "controller FMU", ()),
    "synth": ("synth", "robust controller synthesis (H-infinity / D-K) over a payload range", ()),
    "report": ("report", "one self-contained HTML page of certificates, campaigns, HIL runs and syntheses", ()),
}
_ALIASES = {alias: verb for verb, (_, _, aliases) in VERBS.items() for alias in aliases}


class _Parser(argparse.ArgumentParser):
    """Usage errors as every other bad input: one line naming the problem, exit code 2."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(argv=None) -> argparse.ArgumentParser:
    """The parser of every verb. argv: the command line it is about to parse; then only that
    line's verb gets its options, so only that verb's module is imported. None: all verbs."""
    import qcar

    # The only top-level options (--help, --version) take no value: the first other word is the verb.
    word = None if argv is None else next((a for a in argv if not a.startswith("-")), "")
    verb = _ALIASES.get(word, word)
    # No abbreviated options: "--mas" must be an error, not quietly "--mass".
    parser = _Parser(prog="qcar", allow_abbrev=False, description="Robust active-suspension control on a nonlinear "
                                                                  "quarter-car test rig: simulate, analyse (mu), run "
                                                                  "it on a CAN bus.")
    parser.add_argument("--version", action="version", version=f"qcar {qcar.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    sub.add_parser = functools.partial(sub.add_parser, allow_abbrev=False)
    for name, (module, help, aliases) in VERBS.items():
        p = sub.add_parser(name, help=help, aliases=list(aliases))
        if verb is None or verb == name:
            _add_verb(p, name, module)
    return parser


def _add_verb(parser, name: str, module: str) -> None:
    """The verb's options and run(); a verb whose runtime is missing (the HIL runtime needs
    python-can and cantools) still parses, and says why it cannot run."""
    from importlib import import_module

    try:
        mod = import_module(f"qcar.cli.{module}")
        mod.add_arguments(parser)
    except ImportError as exc:
        why = str(exc)
        parser.set_defaults(run=lambda args: _unavailable(name, why), unavailable=True)
        return
    parser.set_defaults(run=mod.run)


def _unavailable(verb: str, why: str) -> int:
    print(f"qcar {verb}: unavailable ({why})", file=sys.stderr)
    return EXIT_CHECK_FAILED


def _interrupt(signum, frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


@contextlib.contextmanager
def _stop_signals_interrupt():
    """SIGTERM and SIGHUP end a verb as Ctrl-C does (KeyboardInterrupt: its files are cleaned up,
    exit 130), not by the default action that kills the process mid-write (143, 129). SIGHUP
    stays ignored under ``nohup``. Only the main thread can install handlers."""
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGHUP):
            if signal.getsignal(sig) != signal.SIG_IGN:
                old[sig] = signal.signal(sig, _interrupt)
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    parser = build_parser(argv)
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "unavailable", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")   # what parse_args would say
    from qcar.cli.rigpaths import resolve_rig_paths

    resolve_rig_paths(args)   # the documentation's rig/... paths from any directory (a wheel's copy)
    try:
        with _stop_signals_interrupt():
            return int(args.run(args) or 0)
    except ValueError as e:  # UsageError and the libraries' errors (ParamsError, RoadError, ...): all ValueErrors
        print(f"qcar {args.command}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as e:
        by = f" by {e.args[0]}" if e.args and str(e.args[0]).startswith("SIG") else ""
        print(f"qcar {args.command}: interrupted{by}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `qcar trim --json | head`: the reader left; no traceback
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return EXIT_CHECK_FAILED


if __name__ == "__main__":
    sys.exit(main())
