"""Command line: ``tolerance run STUDY [-o DIR] [--samples N] [--seed S]``.

Exit status: 0 success; 1 an error in a study, data file or output folder (one
``error:`` line, no traceback unless ``--debug``); 2 a command-line usage error;
130 interrupted (Ctrl-C); 143 terminated (SIGTERM), 129 hung up (SIGHUP).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
from pathlib import Path

from . import __version__
from .errors import ArgumentError, ToleranceError
from .limits import CRN_SAMPLES, RUN_SAMPLES, TARGETS, VERIFY_SAMPLES
from .quantities import check_seed
from .simulation.execution import ExecutionOptions
from .terminal import escape_controls

__all__ = ["main"]


def _shown(text) -> str:
    """An argument as echoed in a message: quoted with escapes, cut after 40 characters."""
    text = str(text)
    return repr(text[:40]) + ("…" if len(text) > 40 else "")


def _whole(text: str) -> int:
    try:
        return int(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number; got {_shown(text)}") from None


def _positive_int(text: str) -> int:
    value = _whole(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number ≥ 1; got {_shown(value)[1:-1]}")
    return value


def _bounded(upper: int, what: str):
    """A whole number 1 … ``upper`` (``what`` says why the bound)."""
    def parse(text: str) -> int:
        value = _positive_int(text)
        if value > upper:
            raise argparse.ArgumentTypeError(f"must be a whole number ≥ 1 and ≤ {upper:_} ({what}); got {value}")
        return value

    return parse


#: Most worker processes, compiled-kernel threads and rotors per chunk.
_MAX_WORKERS, _MAX_THREADS, _MAX_CHUNK = 256, 1024, 10**7


def _count(limit):
    """A whole number within ``limit`` (:mod:`tolerance.limits`), refused in the words the study file
    and the Python API use for it: ``must be a whole number ≥ 100 and ≤ 10_000_000 (…); got 10000001``."""
    def parse(text: str) -> int:
        try:
            value = _whole(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"{limit.rule}; got {_shown(text)}") from None
        if not limit.holds(value):
            raise argparse.ArgumentTypeError(f"{limit.rule}; got {_shown(value)[1:-1]}")
        return value

    return parse


def _samples(text: str) -> int:
    """Rotors of a run (the study files' limit of study.samples, docs/study-files.md#ranges)."""
    value = _whole(text)
    if not RUN_SAMPLES.holds(value):
        raise argparse.ArgumentTypeError(f"{RUN_SAMPLES.rule}; got {_shown(value)[1:-1]}")
    return value


#: ``--samples auto``: the adaptive procedure chooses the number of rotors (methods §6.6).
_AUTO = "auto"


def _samples_or_auto(text: str) -> int | str:
    if text.strip().lower() == _AUTO:
        return _AUTO
    try:
        return _samples(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"must be a whole number ≥ 2 and ≤ {RUN_SAMPLES.hi:_}, or auto (the study's [adaptive] rule, "
            f"docs/study-files.md#adaptive); got {_shown(text)}") from None


def _rotor_total(study, samples) -> int:
    """Rotors the progress bar counts to: the run's, or an adaptive run's cap (whose rule is
    checked here, before the output folder is claimed)."""
    study = study.with_overrides(samples=samples)
    if not study.auto:
        return study.samples
    from .analysis.adaptive import plan_for

    return plan_for(study).cap_rotors


def _seed(text: str) -> int:
    try:
        return check_seed(int(text.replace("_", "")))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number in 0..2**63-1; got {_shown(text)}") from None


def _size(text: str) -> int:
    from .simulation.memory import parse_size

    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _cluster(text: str):
    from .simulation.backends import parse_cluster

    try:
        return parse_cluster(text)
    except ArgumentError as exc:
        raise argparse.ArgumentTypeError(f"{_shown(exc.value)}: {exc.reason}") from None


def _rates(text: str) -> tuple[float, ...]:
    """Target rates of a trade-off: in (0, 1), distinct, at most :data:`~tolerance.limits.TARGETS`."""
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be rates in (0, 1) separated by commas; got {_shown(text)}") from None
    if not values or not all(0 < v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"must be rates in (0, 1) separated by commas; got {_shown(text)}")
    problem = TARGETS.problem(values)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return values


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1); got {_shown(text)}") from None
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1); got {_shown(text)[1:-1]}")
    return value


def _memory_option(parser) -> None:
    parser.add_argument("--max-memory", type=_size, metavar="SIZE",
                        help="refuse a run that would need more memory, e.g. 8G (default: 80 %% of the available memory)")


def _key_value(text: str) -> str:
    """One ``--set`` argument: ``KEY=VALUE`` as one word (``--set compensation.kappa 0.9`` would
    leave ``0.9`` to argparse as an unrecognised argument, with no hint)."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(
            f"write KEY=VALUE as one argument, without spaces around '=' "
            f"(e.g. --set compensation.kappa=0.9); got {_shown(text)}")
    return text


def _set_option(parser) -> None:
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", type=_key_value,
                        help="change a study value (compensation.kappa=0.8) or, after rig., a value of its rig "
                             "(rig.links.Z.static_errors.da_mm=0.02; in a sensitivity study, not one of its inputs); repeatable; the value is TOML "
                             "(docs/study-files.md#set)")


def _load_study(args):
    """The study file of a command, with its --set overrides applied and validated."""
    from .study.overrides import SET_OPTION, parse_overrides
    from .study.study_file import load_study

    return load_study(args.study, overrides=parse_overrides(args.set, option=SET_OPTION))


def _output_options(parser, *, quiet_help: str, bars: str = "the progress bar") -> None:
    """--force, --no-report, --progress/--no-progress and -q, as every command that writes a folder has them."""
    parser.add_argument("--force", action="store_true", help="replace an existing output folder")
    parser.add_argument("--no-report", dest="report", action="store_false", help="do not write report.pdf")
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None, help=f"always show {bars}")
    g.add_argument("--no-progress", dest="progress", action="store_false", help=f"never show {bars}")
    parser.add_argument("-q", "--quiet", action="store_true", help=quiet_help)


def _output_dir(args, name: str):
    """The output folder (default runs/<name>-<UTC time>), claimed for this command before any
    work is done: refused at once if it holds an earlier result (without --force), a result of
    another kind (even with --force), anything else, is being written by another run, or is not
    writable."""
    from .results.output import claim_output

    out = args.output
    if out is None:
        out = Path("runs") / f"{name}-{_dt.datetime.now(_dt.UTC).strftime('%Y%m%dT%H%M%SZ')}"
    kind = _FOLDER_KIND[args.command]
    return args.exit_stack.enter_context(claim_output(out, force=args.force, kind=kind))


#: The kind of results folder each command writes (tolerance.results.output.KINDS).
_FOLDER_KIND = {"run": "run", "sensitivity": "sensitivity", "validate": "validation", "allocate": "allocation",
                "diff": "diff"}


def _path(path) -> str:
    """A path as printed: one line, its control characters escaped (a name may hold an escape sequence)."""
    return escape_controls(path, keep="")


def _compile_note(args, engine: str, options, rig) -> None:
    """Say so, once, when this run will compile the engine (instead of a bar that sits at 0 %)."""
    from .simulation import aot_kernel
    from .simulation.engines import compile_pending, resolve_engine

    aot_kernel.ANNOUNCE = not args.quiet  # a note when a run on numba's JIT saves the kernel at its end
    try:
        if not args.quiet and resolve_engine(options, engine, rig) == "numba" and compile_pending():
            print("note: compiling the docking engine once (about 20–40 s); later runs load it from the cache",
                  file=sys.stderr, flush=True)
    except ToleranceError:
        pass  # the run itself reports what is wrong with the engine


def _progress(args) -> bool:
    """Progress bars when asked, else only on an interactive terminal and not with -q."""
    return args.progress if args.progress is not None else (sys.stderr.isatty() and not args.quiet)


def _command_line(argv) -> list[str]:
    return ["tolerance", *(sys.argv[1:] if argv is None else argv)]


class _Bars:
    """tqdm progress bars on stderr, one per stage, fed by the analyses' progress callbacks."""

    def __init__(self, enabled: bool, desc: str, unit: str = "rotor", total: int | None = None):
        self.enabled, self.desc, self.unit, self.total = enabled, desc, unit, total
        self.bars: dict = {}

    def _bar(self, stage: str, total: int | None, unit: str):
        if stage not in self.bars:
            from tqdm import tqdm

            self.bars[stage] = tqdm(total=total, unit=unit, unit_scale=True, file=sys.stderr, leave=False,
                                    desc=self.desc if stage == "" else f"{self.desc}: {stage}")
        return self.bars[stage]

    def rotors(self, n: int) -> None:
        self._bar("", self.total, self.unit).update(n)

    def stages(self, stage: str, n: int, total: int) -> None:
        self._bar(stage, total, {"model": "row", "analysis": "output"}.get(stage, "step")).update(n)

    def block(self, check) -> None:
        """After an adaptive block: its number and the largest 2·s/δ so far, beside the rotor bar."""
        ratio = "—" if check.worst_ratio is None else f"{check.worst_ratio:.2f}"
        self._bar("", self.total, self.unit).set_postfix_str(
            f"block {check.block}, 2s/δ {ratio}, qualified ±{100 * check.qualified_half_width:.2g} %", refresh=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for bar in self.bars.values():
            bar.close()
        return False

    @property
    def rotor_callback(self):
        return self.rotors if self.enabled else None

    @property
    def stage_callback(self):
        return self.stages if self.enabled else None

    @property
    def block_callback(self):
        return self.block if self.enabled else None

    @property
    def second_pass_callback(self):
        """The exact percentiles' second pass over the rotors (reading back or simulating again)."""
        return (lambda n: self._bar("percentiles, second pass", self.total, self.unit).update(n)) if self.enabled else None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tolerance",
        description="Statistical tolerance analysis of multi-DOF docking equipment.",
    )
    p.add_argument("--version", action="version", version=f"tolerance {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    r = sub.add_parser("run", help="run a Monte Carlo docking study", description="Run a Monte Carlo docking-accuracy study and write its results folder.")
    r.add_argument("study", type=Path, help="study file (TOML)")
    r.add_argument("-o", "--output", type=Path, metavar="DIR", help="results folder (default runs/<study>-<UTC time>)")
    r.add_argument("--samples", type=_samples_or_auto, metavar="N",
                   help="number of rotors, or auto: blocks until the study's [adaptive] rule holds (JCGM 101 7.9; "
                        "overrides the study)")
    r.add_argument("--seed", type=_seed, metavar="S", help="random seed (overrides the study)")
    r.add_argument("--workers", type=_bounded(_MAX_WORKERS, "processes"), default=1, metavar="W",
                   help="worker processes (numbers do not change)")
    r.add_argument("--chunk-size", type=_bounded(_MAX_CHUNK, "the study files' limit of output.chunk_size"),
                   metavar="R", help="rotors per chunk (memory bound; numbers do not change)")
    r.add_argument("--threads", type=_bounded(_MAX_THREADS, "threads"), metavar="T",
                   help="numba threads (default: all cores; numbers do not change)")
    r.add_argument("--engine", choices=("auto", "numpy", "numba"), default="auto", help="computation engine (default auto)")
    r.add_argument("--cluster", type=_cluster, metavar="C",
                   help="run on Dask: local[:N] starts N local workers; tcp://HOST:PORT, tls://HOST:PORT or a "
                        "scheduler file reaches a running cluster (docs/cluster.md; numbers do not change)")
    k = r.add_mutually_exclusive_group()
    k.add_argument("--keep-samples", dest="keep_samples", action="store_true", default=None,
                   help="write the per-rotor samples file, block by block (default: as the study's "
                        "output.samples_format; parquet if it is \"none\")")
    k.add_argument("--no-keep-samples", dest="keep_samples", action="store_false",
                   help="write no samples file: memory does not grow with --samples; the report draws its "
                        "histograms and distribution functions from the streamed counts")
    _set_option(r)
    _memory_option(r)
    _output_options(r, quiet_help="print only the results folder")
    r.set_defaults(func=_cmd_run)

    sp = sub.add_parser(
        "sensitivity", help="Sobol or Morris sensitivity of the gaps to the D-H parameter errors",
        description="Global sensitivity analysis (SALib) of a study's [sensitivity] table: indices, intervals, "
                    "convergence, linear contributions; writes sensitivity.json, a ranked CSV and report.pdf.",
    )
    sp.add_argument("study", type=Path, help="study file with a [sensitivity] table (TOML)")
    sp.add_argument("--method", choices=("sobol", "morris"), help="method (default: the study's)")
    sp.add_argument("-o", "--output", type=Path, metavar="DIR", help="output folder (default runs/<study>-<method>-<UTC time>)")
    sp.add_argument("--samples", type=_positive_int, metavar="N",
                    help="Sobol base samples (a power of two) or Morris trajectories (overrides the study)")
    sp.add_argument("--seed", type=_seed, metavar="S", help="random seed (overrides the study)")
    sp.add_argument("--workers", type=_bounded(_MAX_WORKERS, "processes"), default=None, metavar="W",
                    help="processes that dock the design's rows and run the SALib analyses (default: the machine's "
                         "cores, at most one per analysis; 1 with --cluster; numbers do not change)")
    sp.add_argument("--threads", type=_bounded(_MAX_THREADS, "threads"), metavar="T",
                    help="numba threads when one process docks the rows (--workers 1; default: all cores; numbers "
                         "do not change)")
    sp.add_argument("--engine", choices=("auto", "numpy", "numba"), default="auto",
                    help="engine that docks the design's rows (default auto: the compiled one where it applies)")
    sp.add_argument("--cluster", type=_cluster, metavar="C",
                    help="run the rows and the analyses on Dask: local[:N] starts N local workers; tcp://HOST:PORT, "
                         "tls://HOST:PORT or a scheduler file reaches a running cluster (docs/cluster.md; numbers "
                         "do not change)")
    sp.add_argument("--top", type=_positive_int, default=8, metavar="K", help="contributors printed per output (default 8)")
    _set_option(sp)
    _memory_option(sp)
    _output_options(sp, quiet_help="print only the output folder", bars="progress bars")
    sp.set_defaults(func=_cmd_sensitivity)

    vp = sub.add_parser(
        "validate", help="validate a simulation against CMM measurements of real dockings",
        description="Compare measured dockings (CMM points, Eq. 18) per group with the study's simulation: "
                    "deviation and decline rates, qualified rates, KS/AD/Welch/TOST tests; per criterion pass, fail "
                    "or not shown (the data show neither).",
    )
    vp.add_argument("study", type=Path, help="study file (TOML) with the [validation] criteria")
    vp.add_argument("--measurements", type=Path, required=True, metavar="FILE", help="measured points (CSV or Parquet)")
    vp.add_argument("--simulation", type=Path, metavar="RUN_DIR",
                    help="results folder of 'tolerance run' of the same study (default: simulate now)")
    vp.add_argument("-o", "--output", type=Path, metavar="DIR", help="output folder (default runs/<study>-validation-<UTC time>)")
    vp.add_argument("--samples", type=_samples, metavar="N", help="rotors of a simulation run now (overrides the study)")
    vp.add_argument("--seed", type=_seed, metavar="S", help="seed of a simulation run now (overrides the study)")
    vp.add_argument("--check", action="store_true",
                    help="exit with status 3 unless the verdict is a pass (a criterion fails or is not shown)")
    _set_option(vp)
    _memory_option(vp)
    _output_options(vp, quiet_help="print only the output folder and the verdict")
    vp.set_defaults(func=_cmd_validate)

    ap = sub.add_parser(
        "allocate", help="allocate D-H tolerances, drive grades and identification accuracy at least cost",
        description="Tolerance allocation of a study's [allocation] table: the least-cost tolerances that reach the "
                    "target qualified rate, verified by a fresh Monte Carlo; the uniform-scaling baseline; cost "
                    "against target for the trade-off modes; writes allocation.json, allocation.csv and report.pdf.",
    )
    ap.add_argument("study", type=Path, help="study file with an [allocation] table (TOML)")
    ap.add_argument("-o", "--output", type=Path, metavar="DIR",
                    help="output folder (default runs/<study>-allocation-<UTC time>)")
    ap.add_argument("--samples", type=_count(CRN_SAMPLES), metavar="N",
                    help="CRN dockings of the optimiser (overrides the study)")
    ap.add_argument("--verify-samples", type=_count(VERIFY_SAMPLES), metavar="N",
                    help="fresh dockings of the verification (overrides the study)")
    ap.add_argument("--seed", type=_seed, metavar="S", help="random seed (overrides the study)")
    ap.add_argument("--targets", type=_rates, metavar="R,R,...",
                    help="target qualified rates of the trade-off, e.g. 0.9,0.95,0.99 (overrides the study)")
    ap.add_argument("--optimiser", choices=("surrogate", "engine"), default="surrogate",
                    help="what the optimiser evaluates: the linear-pose surrogate (default) or the docking engine")
    ap.add_argument("--no-tradeoff", dest="tradeoff", action="store_false", help="skip the cost/target trade-off")
    ap.add_argument("--workers", type=_bounded(_MAX_WORKERS, "processes"), default=None, metavar="W",
                    help="processes for the trade-off points and the verification (default: the machine's cores, at "
                         "most 4; numbers do not change)")
    ap.add_argument("--cluster", type=_cluster, metavar="C",
                    help="run the trade-off points and the verification on Dask: local[:N] starts N local workers; "
                         "tcp://HOST:PORT, tls://HOST:PORT or a scheduler file reaches a running cluster "
                         "(docs/cluster.md; excludes --workers; numbers do not change)")
    ap.add_argument("--check", action="store_true", help="exit with status 3 if the verification does not show the target")
    _set_option(ap)
    _memory_option(ap)
    _output_options(ap, quiet_help="print only the output folder and the verdict", bars="progress bars")
    ap.set_defaults(func=_cmd_allocate)

    dp = sub.add_parser(
        "diff", help="compare two run folders (B − A), paired on common random numbers",
        description="Compare two results folders of 'tolerance run' of one seed, rotor by rotor: per mode the mean "
                    "max(Δ) and σ(Δ) difference B − A with a paired t interval, the qualified-rate difference with "
                    "Newcombe's paired score interval and the discordant rotors, and what changed between the "
                    "resolved studies and rigs; writes diff.json (and report.pdf with --pdf).",
    )
    dp.add_argument("run_a", type=Path, metavar="RUN_A", help="results folder of 'tolerance run' (the baseline A)")
    dp.add_argument("run_b", type=Path, metavar="RUN_B", help="results folder of 'tolerance run' (the what-if B)")
    dp.add_argument("-o", "--output", type=Path, metavar="DIR", help="output folder (default runs/<A>-vs-<B>-<UTC time>)")
    dp.add_argument("--confidence", type=_fraction, metavar="C", help="level of the intervals (default: run A's study's)")
    dp.add_argument("--unpaired", action="store_true",
                    help="compare as independent samples (any seeds and sizes): Welch and Newcombe's independent intervals")
    dp.add_argument("--pdf", dest="report", action="store_true", help="also write report.pdf")
    dp.add_argument("--force", action="store_true", help="replace an existing output folder")
    dp.add_argument("-q", "--quiet", action="store_true", help="print only the output folder")
    dp.set_defaults(func=_cmd_diff)

    rp = sub.add_parser(
        "report", help="render the PDF report of a results folder",
        description="Re-render the report of a results folder of 'tolerance run', 'tolerance sensitivity', "
                    "'tolerance validate', 'tolerance allocate' or 'tolerance diff' from its saved results "
                    "(nothing is recomputed).",
    )
    rp.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="results folder of 'tolerance run', 'sensitivity', 'validate', 'allocate' or 'diff'")
    rp.add_argument("--html", action="store_true", help="also write report.html (figures in figures/)")
    rp.add_argument("--no-pdf", dest="pdf", action="store_false", help="skip the PDF (with --html: HTML only)")
    rp.add_argument("--sensitivity", type=Path, metavar="SENS_DIR",
                    help="add the sensitivity section of a 'tolerance sensitivity' folder to an accuracy report")
    rp.add_argument("--validation", type=Path, metavar="VAL_DIR",
                    help="add the validation section of a 'tolerance validate' folder to an accuracy report")
    rp.set_defaults(func=_cmd_report)
    return p


def _cmd_sensitivity(args) -> int:
    from .analysis.sensitivity.design import setup
    from .analysis.sensitivity.run import run_sensitivity
    from .results.sensitivity_folder import write_sensitivity

    su = setup(_load_study(args), method=args.method, samples=args.samples, seed=args.seed)  # validate first
    _refuse_drawn_overrides(args, su)
    out = _output_dir(args, f"{su.study.name}-{su.method}")
    if args.workers is not None:
        workers = args.workers  # with --cluster, anything but 1 is refused (one line) before any work
    else:
        workers = 1 if args.cluster is not None else max(1, min(os.cpu_count() or 1, len(su.modes) * len(su.outputs)))
    _compile_note(args, args.engine, su.study.options, su.study.rig)
    with _Bars(_progress(args), su.study.name) as bars:
        execution = ExecutionOptions(workers=workers, progress=bars.stage_callback, max_memory=args.max_memory,
                                     cluster=args.cluster, engine=args.engine, threads=args.threads)
        result = run_sensitivity(su, command=args.command_line, execution=execution)
    errors: list[str] = []
    write_sensitivity(result, out, force=args.force)
    _render_report(args, out, errors)
    print(_path(out) if args.quiet else result.summary(top=args.top))
    if not args.quiet:
        print(f"\nresults written to {_path(out)}/ (wall time {result.timing['total']:.1f} s, seed {result.setup.seed})")
    return _report_failed(args, out, errors) if errors else 0


def _refuse_drawn_overrides(args, su) -> None:
    """A ``--set rig.…`` of a value the sensitivity design draws (a listed static error, a listed
    drive's precision) would change nothing: refuse it rather than record a change that did not act."""
    import re

    from .study.overrides import parse_overrides

    drawn = {i.alias for i in su.inputs} | {i.name for i in su.inputs}
    for o in parse_overrides(args.set):
        if o.file != "rig":
            continue
        m = re.fullmatch(r"links\.(\w+|\[\d+\])\.static_errors\.(\w+?)_[a-z]+", o.field)
        d = re.fullmatch(r"drives\.(\w+)\.precision_[a-z]+", o.field)
        if m:
            link, param = m.groups()
            names = {f"{link}.{param}"} if not link.startswith("[") else {f"link{int(link[1:-1]) + 1}.{param}"}
        elif d:
            names = {d.group(1)}
        else:
            continue
        if names & drawn:
            raise ToleranceError(f"--set {o.text}: {next(iter(names & drawn))} is an input of the sensitivity design, "
                                 "drawn from its [[sensitivity.inputs]] tolerance, so the rig's value is not used; "
                                 "change its tolerance with --set sensitivity.inputs[…].tolerance_… instead")


def _render_report(args, out, errors: list[str]) -> None:
    """The report of the results folder ``out``, which is already in place (the results never wait
    on their report): a failure or an interrupt while rendering is added to ``errors``, never raised."""
    if not args.report:
        return
    from .report.render import write_report

    try:
        write_report(out)
    except KeyboardInterrupt as exc:  # the results are saved: keep them, skip the report
        from .simulation.lifeline import Terminated

        errors.append(f"{exc.word} while rendering it" if isinstance(exc, Terminated) else _INTERRUPTED)
        args.report_status = exc.exit_status if isinstance(exc, Terminated) else 130
    except Exception as exc:  # the results must survive a failed report
        if args.debug:
            import traceback

            traceback.print_exc()
        errors.append(str(exc) if isinstance(exc, ToleranceError) else f"{type(exc).__name__}: {exc}")


_INTERRUPTED = "interrupted while rendering it"


def _report_failed(args, out, errors) -> int:
    """One line: the report is missing, the results are kept, and how to render it again; the exit
    status is 1, or what :func:`_render_report` set for a signal (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP)."""
    print(escape_controls(f"error: report not written ({errors[0]}); the results are saved in {out}/; "
                          f"re-render with: tolerance report {out}", keep=""), file=sys.stderr)
    return getattr(args, "report_status", 1)


def _cmd_validate(args) -> int:
    from .analysis.validation.run import run_validation
    from .analysis.validation.simulated import Simulation
    from .results.run_folder import load_run
    from .results.validation_folder import write_validation
    from .study.measurements import check_path

    study = _load_study(args)
    check_path(args.measurements)
    if args.simulation is not None and args.output is not None:
        sim, target = args.simulation.resolve(), args.output.resolve()
        if target == sim or sim in target.parents or target in sim.parents:
            raise ToleranceError(f"{args.output}: is, holds or lies inside the simulation folder {args.simulation} "
                                 "this validation reads; choose another -o")
    total = _rotor_total(study, args.samples) if args.simulation is None else None
    out = _output_dir(args, f"{study.name}-validation")
    simulation = Simulation.from_folder(load_run(args.simulation)) if args.simulation is not None else None
    if simulation is None:
        _compile_note(args, "auto", study.options, study.rig)
    with _Bars(_progress(args), study.name, total=total) as bars:
        result = run_validation(study, args.measurements, simulation=simulation, samples=args.samples,
                                seed=args.seed, command=args.command_line,
                                execution=ExecutionOptions(progress=bars.rotor_callback, max_memory=args.max_memory))
    errors: list[str] = []
    write_validation(result, out, force=args.force)
    _render_report(args, out, errors)
    return _finish(args, out, result, errors, result.verdict)  # pass, fail or not shown; --check: 3 unless pass


def _finish(args, out, result, errors: list[str], verdict: str, tail: str = "") -> int:
    """Print the summary (or, with -q, the folder and the verdict) and return the exit status:
    1 if the report failed, 3 with --check if the verdict is not a pass, else 0."""
    if args.quiet:
        print(_path(out))
        print("VERDICT: " + verdict)
    else:
        print(result.summary())
        print(f"\nresults written to {_path(out)}/{tail}")
    if errors:
        return _report_failed(args, out, errors)
    return 3 if args.check and not result.passed else 0


def _cmd_allocate(args) -> int:
    from .analysis.allocation.rig import rig_inputs
    from .analysis.allocation.rig_study import run_allocation
    from .results.allocation_folder import write_allocation

    study = _load_study(args)
    rig_inputs(study)  # the [allocation] table is checked before any work
    out = _output_dir(args, f"{study.name}-allocation")
    if args.workers is not None:
        workers = args.workers  # with --cluster: an error unless 1, as for `tolerance run`
    else:
        workers = 1 if args.cluster is not None else max(1, min(os.cpu_count() or 1, 4))
    with _Bars(_progress(args), study.name) as bars:
        execution = ExecutionOptions(progress=bars.stage_callback, max_memory=args.max_memory, workers=workers,
                                     cluster=args.cluster)
        result = run_allocation(study, samples=args.samples, seed=args.seed, targets=args.targets,
                                verify_samples=args.verify_samples, optimiser=args.optimiser, tradeoff=args.tradeoff,
                                command=args.command_line, execution=execution)
    errors: list[str] = []
    write_allocation(result, out, force=args.force)
    _render_report(args, out, errors)
    return _finish(args, out, result, errors, "pass" if result.passed else "not shown",
                   f" (wall time {result.timing['total']:.1f} s, seed {result.seed})")


def _cmd_diff(args) -> int:
    from .analysis.diff.compare import diff_runs
    from .results.diff_folder import write_diff
    from .results.run_folder import load_run

    a, b = load_run(args.run_a), load_run(args.run_b)  # two run folders first: that error is the one to see
    if args.output is not None:
        target = args.output.resolve()
        for run in (args.run_a, args.run_b):
            if target == run.resolve() or run.resolve() in target.parents:
                raise ToleranceError(f"{args.output}: is or lies inside the run folder {run} this diff reads; "
                                     "choose another -o")
    result = diff_runs(a, b, confidence=args.confidence, unpaired=args.unpaired, command=args.command_line)
    if args.output is None:
        names = [run.resolve().name[:96] for run in (args.run_a, args.run_b)]  # a name the file system can hold
        args.output = Path("runs") / (f"{names[0]}-vs-{names[1]}-{_dt.datetime.now(_dt.UTC).strftime('%Y%m%dT%H%M%SZ')}")
    out = _output_dir(args, "diff")
    errors: list[str] = []
    write_diff(result, out, force=args.force)
    _render_report(args, out, errors)
    print(_path(out) if args.quiet else result.summary())
    if not args.quiet:
        print(f"\nresults written to {_path(out)}/")
    return _report_failed(args, out, errors) if errors else 0


def _cmd_report(args) -> int:
    from .report.render import write_report

    if not args.pdf and not args.html:
        print("error: nothing to write: --no-pdf without --html", file=sys.stderr)
        return 2
    written = write_report(args.run_dir, html=args.html, pdf=args.pdf, sensitivity=args.sensitivity,
                           validation=args.validation)
    for kind in ("pdf", "html"):
        if kind in written:
            print(_path(written[kind]))
    return 0


def _cmd_run(args) -> int:
    from .analysis.accuracy import run_study
    from .results.output import assemble_folder
    from .results.run_folder import write_run
    from .results.samples_writer import check_disk, samples_file_bytes, samples_writer

    study = _load_study(args)
    if args.keep_samples is not None and (study.samples_format == "none") == args.keep_samples:
        # recorded like --set, so that the resolved study.toml and the provenance say so
        args.set = [*args.set, f'output.samples_format="{"parquet" if args.keep_samples else "none"}"']
        study = _load_study(args)
    total = _rotor_total(study, args.samples)
    out = _output_dir(args, study.name)
    _compile_note(args, args.engine, study.options, study.rig)
    n = total  # an adaptive run: its cap
    check_disk(out.resolve().parent, samples_file_bytes(n, len(study.modes), study.samples_format),
               what=f"the samples file of {n:,} rotors in {len(study.modes)} modes")
    errors: list[str] = []
    with assemble_folder(out, force=args.force) as tmp:
        writer = samples_writer(tmp, study.samples_format, [m.name for m in study.modes])
        try:
            with _Bars(_progress(args), study.name, total=total) as bars:
                execution = ExecutionOptions(chunk_size=args.chunk_size, workers=args.workers, engine=args.engine,
                                             progress=bars.rotor_callback, threads=args.threads,
                                             max_memory=args.max_memory, cluster=args.cluster)
                result = run_study(
                    study, samples=args.samples, seed=args.seed, execution=execution,
                    command=args.command_line, on_block=bars.block_callback,
                    on_chunk=writer, reread=writer.read_back if writer is not None else None,
                    second_progress=bars.second_pass_callback,
                )
        finally:
            if writer is not None:
                writer.close()
        if result.adaptive is not None and result.adaptive.capped:
            from .summaries.accuracy import adaptive_cap_warning

            print(escape_controls(adaptive_cap_warning(result.to_dict()), keep=""), file=sys.stderr)
        write_run(result, out, force=args.force, into=tmp)
    _render_report(args, out, errors)  # the folder is in place: the results never wait on the report
    if errors:
        print(result.summary() if not args.quiet else _path(out))
        return _report_failed(args, out, errors)
    if args.quiet:
        print(_path(out))
    else:
        print(result.summary())
        print(f"\nresults written to {_path(out)}/ (wall time {result.provenance['wall_time_s']:.2f} s, seed {result.seed})")
    return 0


def main(argv=None) -> int:
    """Entry point; returns the exit status."""
    from contextlib import ExitStack

    from .simulation.lifeline import Terminated, signals_as_interrupt

    parser = _parser()
    args = parser.parse_args(argv)
    args.command_line = _command_line(argv)
    try:
        with signals_as_interrupt(), ExitStack() as stack:  # SIGTERM, SIGHUP: the clean-up of Ctrl-C
            args.exit_stack = stack
            return args.func(args)
    except Terminated as exc:
        print(f"{exc.word}; no results folder was written", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("interrupted; no results folder was written", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our output went away (e.g. `| head`): the results are written
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115
        except OSError:
            pass
        return 0
    except Exception as exc:  # every error is one line; the traceback only with --debug
        if args.debug:
            raise
        print(f"error: {_one_line(_set_named(args, exc))}", file=sys.stderr)
        return 1


def _set_named(args, exc: BaseException) -> BaseException:
    """An error of the study file that a check after loading (e.g. of the [sensitivity] table)
    found in a value given with --set names that --set option, as the schema's errors do."""
    from .errors import StudyFileError

    if not (isinstance(exc, StudyFileError) and getattr(args, "set", None) and exc.path == str(args.study)):
        return exc
    from .study.overrides import SET_OPTION, attribute, parse_overrides

    try:
        fields = {o.label: o.field for o in parse_overrides(args.set, option=SET_OPTION) if o.file == "study"}
    except StudyFileError:
        return exc
    return attribute(exc, fields, note=False)


#: The command-line option of each keyword argument that an :class:`ArgumentError` can name.
_OPTIONS = {"samples": "--samples", "seed": "--seed", "cluster": "--cluster", "workers": "--workers",
            "threads": "--threads", "engine": "--engine", "chunk_size": "--chunk-size", "max_memory": "--max-memory"}


def _one_line(exc: BaseException) -> str:
    """An exception as one line: the tool's own messages as they are (a bad argument named by its
    option), anything else with its type, a hint to --debug, and no raw control characters."""
    if isinstance(exc, ArgumentError) and exc.argument in _OPTIONS:
        text = exc.as_option(_OPTIONS[exc.argument])
    elif isinstance(exc, ToleranceError):
        text = str(exc)
    elif isinstance(exc, MemoryError):
        text = ("out of memory; use fewer rotors (--samples), a smaller --chunk-size or fewer --workers "
                "(run with --debug for the traceback)")
    else:
        text = f"{type(exc).__name__}: {exc} (unexpected; run with --debug for the traceback)"
    text = " ".join(text.split("\n"))
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
