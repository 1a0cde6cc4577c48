"""The ahead-of-time docking kernel: numba's compiled :func:`.jit.run_range` saved as an object
file once, and loaded later without numba.

Why: a run that imports numba pays ~0.5 s before its first rotor (the import, and the refresh of
numba's target registry before any cached function loads; ``benchmarks/README.md``); loading
the object (its key and the link) takes ~20 ms and no numba.

:func:`build` (numba needed) compiles a C-ABI entry per kernel function (arrays as a pointer and
their shape, bools and ints as ``int64``, floats as ``double``; the status as the result) around
the very overloads numba's JIT runs, takes the object code numba's own cache would store
(``CodeLibrary.serialize_using_object_code``), and writes it with ``meta.json`` into the kernel
cache. :func:`load` links it with llvmlite's public OrcJIT API (``JITLibraryBuilder``, no numba)
into a :class:`Kernel`, whose calls through ctypes release the GIL.

The cache is ``$TOLERANCE_KERNEL_CACHE``, else ``$XDG_CACHE_HOME/tolerance/kernels``
(``~/.cache/tolerance/kernels``), one folder per key (:func:`key`: the kernel's sources, the numba
and llvmlite versions, the target and the host CPU). Nothing here is ever an error for a run: a
missing, stale or unreadable object, a link that fails, or a numba whose internals the build
does not find, and the engine runs on numba's JIT. ``TOLERANCE_AOT=0`` turns this loader off.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from ...versions import installed_version
from . import sources
from .args import Outputs, Rotors, Shared, Work

__all__ = ["enabled", "cache_root", "key", "kernel_dir", "build", "load", "Kernel", "signature", "build_at_exit"]

#: Bump to invalidate every cached kernel (a change of the C ABI below).
ABI = 2
_SOURCES = (*sources.COMPILED, "aot.py")
_RUN, _LC = "tol_run_range", "tol_link_constants"
_DTYPES = {"<f8": "float64", "<i8": "int64", "|b1": "bool"}
#: The kernel's structures in the order of its arguments after ``lo, hi``.
_STRUCTS = (("rotors", Rotors), ("shared", Shared), ("work", Work), ("outputs", Outputs))
#: Symbols numba's code may reference and only numba's runtime defines: NRT_decref's call of an array's
#: destructor, reached only when a call drops the last reference of a managed array (the kernel sees
#: unmanaged views only). Bound to ``abort`` in the kernel's own library.
_NUMBA_ONLY = ("NRT_MemInfo_call_dtor",)

#: Say on stderr that a kernel is being saved (the command line sets it unless -q).
ANNOUNCE = False


def enabled() -> bool:
    """False when ``TOLERANCE_AOT`` is ``0`` (or ``no``/``off``/``false``)."""
    return os.environ.get("TOLERANCE_AOT", "1").strip().lower() not in ("0", "no", "off", "false")


def cache_root() -> Path:
    env = os.environ.get("TOLERANCE_KERNEL_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "tolerance" / "kernels"


def key() -> dict:
    """What a kernel object is valid for (``llvmlite.binding`` is imported for the host's CPU)."""
    import llvmlite.binding as ll

    try:
        features = ll.get_host_cpu_features().flatten()
    except RuntimeError:
        features = ""
    return {
        "abi": ABI,
        "source_sha256": sources.digest(_SOURCES),
        "numba": installed_version("numba"),
        "llvmlite": installed_version("llvmlite"),
        "triple": ll.get_process_triple(),
        "cpu": ll.get_host_cpu_name(),
        "cpu_features": features,
        "numba_cpu_env": [os.environ.get("NUMBA_CPU_NAME"), os.environ.get("NUMBA_CPU_FEATURES"),
                          os.environ.get("NUMBA_ENABLE_AVX")],
        # numba's vectorisers and vector libm: SLP with SVML could merge the kernels' per-lane libm
        # calls into a vector call, which gives other bits (off by default)
        "numba_codegen_env": [os.environ.get(v) for v in ("NUMBA_SLP_VECTORIZE", "NUMBA_LOOP_VECTORIZE",
                                                          "NUMBA_DISABLE_INTEL_SVML", "NUMBA_OPT")],
    }


def kernel_dir(k: dict | None = None) -> Path:
    k = key() if k is None else k
    digest = hashlib.sha256(json.dumps(k, sort_keys=True).encode()).hexdigest()[:20]
    return cache_root() / f"docking-{digest}"


# --------------------------------------------------------------------------- signature / C ABI


def _structs(a, work) -> tuple:
    return (a.rotors, a.shared, work, a.outputs)


def signature(a, work=None) -> list:
    """``[name, kind, dtype, ndim]`` of each field of the kernel's structures (after ``lo, hi``) for the
    arguments ``a`` (a :class:`~.args.KernelArgs`): kind ``array`` (dtype ``float64``/``int64``/``bool``),
    ``bool``, ``int`` or ``float``."""
    sig = []
    for (sname, _), struct in zip(_STRUCTS, _structs(a, a.work() if work is None else work), strict=True):
        for field, v in zip(struct._fields, struct, strict=True):
            name = f"{sname}.{field}"
            if isinstance(v, np.ndarray):
                if v.dtype.str not in _DTYPES:
                    raise TypeError(f"kernel argument {name}: dtype {v.dtype} has no C type here")
                sig.append([name, "array", _DTYPES[v.dtype.str], v.ndim])
            elif isinstance(v, (bool, np.bool_)):
                sig.append([name, "bool", None, 0])
            elif isinstance(v, (int, np.integer)):
                sig.append([name, "int", None, 0])
            elif isinstance(v, (float, np.floating)):
                sig.append([name, "float", None, 0])
            else:
                raise TypeError(f"kernel argument {name}: {type(v).__name__} has no C type here")
    return sig


def _ctypes_of(sig) -> list:
    I64, F64, P = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
    out = [I64, I64]  # lo, hi
    for _, kind, _, ndim in sig:
        out += [P] + [I64] * ndim if kind == "array" else [F64 if kind == "float" else I64]
    return out


def _c_values(sig, values) -> list:
    """The C arguments of ``values`` (checked against ``sig`` first: dtype, dimensions,
    C-contiguity, alignment), shapes taken from the arrays themselves."""
    vals = []
    for (name, kind, dtype, ndim), v in zip(sig, values, strict=True):
        if kind == "array":
            if not (isinstance(v, np.ndarray) and v.dtype.str in _DTYPES and _DTYPES[v.dtype.str] == dtype
                    and v.ndim == ndim and v.flags.c_contiguous and v.flags.aligned):
                raise TypeError(f"kernel argument {name}: need a C-contiguous {ndim}-d {dtype} array")
            vals.append(v.ctypes.data)
            vals.extend(int(d) for d in v.shape)
        elif kind == "float":
            vals.append(float(v))
        else:
            vals.append(int(v))
    return vals


class Kernel:
    """The loaded kernel: :meth:`link_constants`, :meth:`accepts`, :meth:`binder`."""

    def __init__(self, run_addr: int, lc_addr: int, meta: dict, keepalive):
        self.meta = meta
        self.sig = meta["signature"]
        self._run = ctypes.CFUNCTYPE(ctypes.c_int64, *_ctypes_of(self.sig))(run_addr)
        P, I64 = ctypes.c_void_p, ctypes.c_int64
        self._lc = ctypes.CFUNCTYPE(I64, I64, P, P, P)(lc_addr)
        self._keepalive = keepalive

    def link_constants(self, nominal, slots, lc) -> None:
        n = nominal.shape[0]
        for a, dt, shape in ((nominal, np.float64, (n, 5)), (slots, np.int64, (n,)), (lc, np.float64, (n, 6))):
            if not (a.dtype == dt and a.shape == shape and a.flags.c_contiguous):
                raise TypeError(f"link_constants: need a C-contiguous {shape} {np.dtype(dt)} array")
        if self._lc(n, nominal.ctypes.data, slots.ctypes.data, lc.ctypes.data):
            raise RuntimeError("the compiled link constants failed")

    def accepts(self, a) -> bool:
        """The object was built for these argument types (names, kinds, dtypes, dimensions)."""
        try:
            return signature(a) == self.sig
        except TypeError:
            return False

    def binder(self, a):
        """``bind()`` for :func:`~.chunks.run_chunks`: one thread's ``call(lo, hi) -> status`` on the
        arguments ``a`` with work arrays of its own (kept alive by the call)."""
        def bind():
            work = a.work()
            vals = _c_values(self.sig, [v for s in _structs(a, work) for v in s])

            def call(lo, hi, work=work):
                return self._run(lo, hi, *vals)

            return call

        return bind


# --------------------------------------------------------------------------- load (no numba)

_loaded: dict = {}
_loading = threading.RLock()


def _link(obj: bytes):
    """``(tracker, run address, link_constants address)`` of the object linked in memory (OrcJIT)."""
    import llvmlite.binding as ll

    ll.initialize_native_target()
    ll.initialize_native_asmprinter()
    lljit = ll.create_lljit_compiler()
    abort = ctypes.cast(ctypes.CDLL(None).abort, ctypes.c_void_p).value
    lib = ll.JITLibraryBuilder().add_object_img(obj).add_current_process()
    for name in _NUMBA_ONLY:
        lib.import_symbol(name, abort)
    tracker = lib.export_symbol(_RUN).export_symbol(_LC).link(lljit, "tolerance_docking")
    return (lljit, tracker), tracker[_RUN], tracker[_LC]


def _load(folder: Path, k: dict) -> Kernel | None:
    meta_file, obj_file = folder / "meta.json", folder / "kernel.o"
    if not (meta_file.is_file() and obj_file.is_file()):
        return None
    meta = json.loads(meta_file.read_text())
    if meta.get("key") != k:
        return None  # stale (or another machine's)
    obj = obj_file.read_bytes()
    if hashlib.sha256(obj).hexdigest() != meta.get("object_sha256"):
        return None  # truncated or altered
    keep, run_addr, lc_addr = _link(obj)
    if not run_addr or not lc_addr:
        return None
    return Kernel(run_addr, lc_addr, meta, keep)


def load(refresh: bool = False) -> Kernel | None:
    """The ahead-of-time kernel for these sources and this machine, or None (turned off, not
    built, stale, unreadable, not linkable: never an exception). Loaded once per process and cache folder."""
    if not enabled():
        return None
    root = str(cache_root())
    with _loading:  # the overlapped chunks of a run (threads) load it once
        if refresh or root not in _loaded:
            try:
                k = key()
                _loaded[root] = _load(kernel_dir(k), k)
            except Exception:  # noqa: BLE001 - any failure: numba's path instead
                _loaded[root] = None
        return _loaded[root]


# --------------------------------------------------------------------------- build (numba)


def _entry_source(sig) -> str:
    """Python source of the C-ABI entry: pointers and shapes to ``carray`` views in the kernel's
    structures, then the JIT's ``run_range``."""
    params, fields = ["lo", "hi"], {s: [] for s, _ in _STRUCTS}
    for i, (name, kind, _dt, ndim) in enumerate(sig):
        if kind == "array":
            dims = [f"a{i}_{d}" for d in range(ndim)]
            params += [f"a{i}_p", *dims]
            value = f"carray(a{i}_p, ({', '.join(dims)},))"
        else:
            params.append(f"a{i}")
            value = f"a{i} != 0" if kind == "bool" else f"a{i}"
        fields[name.split(".")[0]].append(value)
    structs = ", ".join(f"{cls.__name__}({', '.join(fields[s])})" for s, cls in _STRUCTS)
    return f"def entry({', '.join(params)}):\n    return run_range(lo, hi, {structs})\n"


def _c_abi(ctx, compiled, names):
    """An LLVM module of C-ABI wrappers ``int64 name(args...)``: the numba function's result, or −1
    when it reports an error by numba's calling convention."""
    from llvmlite import ir

    mod = ir.Module("tolerance_aot_wrappers")
    for cres, cname in zip(compiled, names, strict=True):
        fd = cres.fndesc
        callee = ir.Function(mod, ctx.call_conv.get_function_type(fd.restype, fd.argtypes), fd.llvm_func_name)
        wrap = ir.Function(mod, ir.FunctionType(ir.IntType(64), [ctx.get_value_type(t) for t in fd.argtypes]), cname)
        b = ir.IRBuilder(wrap.append_basic_block("entry"))
        status, out = ctx.call_conv.call_function(b, callee, fd.restype, fd.argtypes, wrap.args)
        b.ret(b.select(status.is_error, ir.Constant(ir.IntType(64), -1), out))
    return mod


def _object(sig: list) -> bytes:
    """The object code of both entries (numba's JIT target machine: what its JIT runs)."""
    from numba import carray, njit
    from numba import types as nbt
    from numba.core.compiler_lock import global_compiler_lock

    from .jit import link_constants, run_range

    scalar = {"bool": nbt.int64, "int": nbt.int64, "float": nbt.float64}
    elem = {"float64": nbt.float64, "int64": nbt.int64, "bool": nbt.boolean}
    argtys = [nbt.int64] * 2
    for _name, kind, dt, ndim in sig:
        argtys += [nbt.CPointer(elem[dt])] + [nbt.int64] * ndim if kind == "array" else [scalar[kind]]
    ns = {"carray": carray, "run_range": run_range, **{cls.__name__: cls for _, cls in _STRUCTS}}
    exec(compile(_entry_source(sig), "<tolerance aot entry>", "exec"), ns)  # noqa: S102 - generated above

    def lc_entry(n, nominal_p, slots_p, lc_p):
        link_constants(carray(nominal_p, (n, 5)), carray(slots_p, (n,)), carray(lc_p, (n, 6)))
        return 0

    lc_tys = [nbt.int64, nbt.CPointer(nbt.float64), nbt.CPointer(nbt.int64), nbt.CPointer(nbt.float64)]
    with global_compiler_lock:
        compiled = []
        for fn, tys in ((ns["entry"], argtys), (lc_entry, lc_tys)):
            d = njit(nbt.int64(*tys), no_cpython_wrapper=True, no_cfunc_wrapper=True)(fn)
            compiled.append(d.overloads[tuple(tys)])
        ctx = compiled[0].target_context
        lib = ctx.codegen().create_library("tolerance_aot")
        lib.enable_object_caching()
        for cres in compiled:
            lib.add_linking_library(cres.library)
        lib.add_ir_module(_c_abi(ctx, compiled, (_RUN, _LC)))
        lib.finalize()
        _name, kind, (obj, _bitcode) = lib.serialize_using_object_code()
    if kind != "object" or not isinstance(obj, bytes):
        raise TypeError(f"numba gave no object code ({kind!r})")
    return obj


def build(sig: list) -> Path:
    """Compile the kernel for argument signature ``sig`` (:func:`signature`) and write it into the
    cache; returns its folder. Needs numba (any error: the kernel is not saved)."""
    k = key()
    obj = _object(sig)
    _link(obj)  # links here, so that a load can: a symbol missing from this process is an error now
    meta = {"key": k, "signature": sig, "entries": [_RUN, _LC], "object_sha256": hashlib.sha256(obj).hexdigest(),
            "python": sys.version.split()[0]}
    final_dir = kernel_dir(k)
    final_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=final_dir.parent))
    try:
        (tmp / "kernel.o").write_bytes(obj)
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
        if final_dir.exists():  # an older build under this key (e.g. corrupt): set aside, then replace
            old = Path(tempfile.mkdtemp(prefix=".old-", dir=final_dir.parent))
            os.replace(final_dir, old / "k")
            shutil.rmtree(old, ignore_errors=True)
        os.replace(tmp, final_dir)
    except OSError:
        if not (final_dir / "meta.json").is_file():  # not another process's build either
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    _loaded.pop(str(cache_root()), None)
    return final_dir


_pending: dict = {}


def build_at_exit(a) -> None:
    """After a docking on numba's JIT: build the ahead-of-time kernel for ``a``'s argument
    types once, at the exit of this (main) process, unless it is off or already loadable."""
    if _pending or not enabled():
        return
    import multiprocessing

    if multiprocessing.parent_process() is not None:
        return  # a worker process: the main process builds it
    try:
        sig = signature(a)
    except TypeError:
        return
    kern = load()
    if kern is not None and kern.sig == sig:
        return
    import atexit

    with _loading:  # once, whichever thread's docking comes first
        if _pending:
            return
        _pending["sig"] = sig
    atexit.register(build_quietly, sig)


def build_quietly(sig) -> Path | None:
    """:func:`build`, never failing: None (and a note with :data:`ANNOUNCE`) when it could not."""
    import time

    t0 = time.perf_counter()
    if ANNOUNCE:
        print("note: saving the compiled docking kernel for a faster start of later runs (once)",
              file=sys.stderr, flush=True)
    try:
        return build(sig)
    except Exception as e:  # noqa: BLE001 - never fail a finished run for it
        if ANNOUNCE:
            print(f"note: the docking kernel was not saved ({type(e).__name__}: {e})", file=sys.stderr)
        return None
    finally:
        _pending.clear()
        if ANNOUNCE and time.perf_counter() - t0 > 5:
            print(f"note: saved in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
