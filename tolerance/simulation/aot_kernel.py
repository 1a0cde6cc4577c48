"""The ahead-of-time docking kernel: numba's rotor-range kernel built once into an object file,
loaded later without numba.

:func:`build` (numba needed) compiles the lane kernel ``numba_lanes.run_range`` and
``numba_kernels.link_constants`` behind small C-ABI entry points (generated from the argument
types that :func:`~.compiled.kernel_args` hands the kernel: an array is its data pointer and
its shape, a bool or int an ``int64``, a float a ``double``) and writes the machine code numba's
own JIT would run, ``kernel.o``, with ``meta.json``, into the kernel cache. :func:`load` (no
numba: ``llvmlite.binding``'s MCJIT links the object in memory, ~30 ms) gives a
:class:`Kernel` whose calls go through ctypes, which releases the GIL, so that Python threads
run rotor chunks side by side.

The cache is ``$TOLERANCE_KERNEL_CACHE``, else ``$XDG_CACHE_HOME/tolerance/kernels``
(``~/.cache/tolerance/kernels``), one folder per key: the sha256 of the kernel's sources
(``numba_engine.py``, ``numba_lanes.py``, ``numba_kernels.py``, ``lanes.py``, ``compiled.py``,
this file), the numba and
llvmlite versions, the target triple and the host CPU's name and features. A missing, stale
or unreadable kernel is not an error: :func:`load` returns None and the engine runs on
numba. ``TOLERANCE_AOT=0`` turns this loader off.

An error inside the kernel (numba's static exceptions, e.g. a ``ZeroDivisionError``) is
raised as numba raises it: the object holds numba's pickle of ``(class, args, location)``.
"""

from __future__ import annotations

import ctypes
import hashlib
import itertools
import json
import os
import shutil
import struct
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from ..versions import installed_version
from . import cancel, kernel_cache

__all__ = ["enabled", "cache_root", "key", "kernel_dir", "build", "load", "Kernel", "signature", "build_at_exit"]

#: Bump to invalidate every cached kernel (a change of the C ABI below).
ABI = 1
_HERE = Path(__file__).resolve().parent
_SOURCES = (*kernel_cache.SOURCES, "compiled.py", "aot_kernel.py")
_RUN, _LC = "tol_run_range", "tol_link_constants"
_DTYPES = {"<f8": "float64", "<i8": "int64", "|b1": "bool"}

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
        "source_sha256": kernel_cache.sources_digest(_HERE, _SOURCES),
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


def signature(named: dict) -> list:
    """``[name, kind, dtype, ndim]`` of each kernel argument (after ``lo, hi, c``): kind
    ``array`` (dtype ``float64``/``int64``/``bool``), ``bool``, ``int`` or ``float``."""
    sig = []
    for name, v in named.items():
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
    out = [I64, I64, I64]  # lo, hi, c
    for _, kind, _, ndim in sig:
        out += [P] + [I64] * ndim if kind == "array" else [F64 if kind == "float" else I64]
    return out + [P]  # excinfo_t** out


def _c_values(sig, named: dict) -> list:
    """The C arguments of ``named`` (checked against ``sig`` first: dtype, dimensions,
    C-contiguity, alignment, writeable outputs), shapes taken from the arrays themselves."""
    vals = []
    for (name, kind, dtype, ndim), v in zip(sig, named.values(), strict=True):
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


class _ExcInfo(ctypes.Structure):  # numba.core.callconv's excinfo_t
    _fields_ = [("pickle", ctypes.c_void_p), ("size", ctypes.c_int32), ("hash", ctypes.c_void_p),
                ("fn", ctypes.c_void_p), ("nargs", ctypes.c_int32)]


def _raise(code: int, excp: ctypes.c_void_p):
    """Raise what numba raises for this status: its static exception is a pickled
    ``(class, args, location)`` constant of the object."""
    import pickle

    if code > 0 and excp.value:
        info = _ExcInfo.from_address(excp.value)
        if not info.fn and info.nargs == 0 and info.pickle and info.size > 0:
            cls, args, loc = pickle.loads(ctypes.string_at(info.pickle, info.size))
            exc = cls(*args)
            if loc and hasattr(exc, "add_note"):
                exc.add_note(f"raised in the compiled kernel: {loc[0]} ({loc[1]}:{loc[2]})")
            raise exc
    raise RuntimeError(f"the compiled docking kernel failed (status {code})")


class Kernel:
    """The loaded kernel: :meth:`link_constants`, :meth:`accepts`, :meth:`run`."""

    def __init__(self, run_addr: int, lc_addr: int, meta: dict, keepalive):
        self.meta = meta
        self.sig = meta["signature"]
        self._run = ctypes.CFUNCTYPE(ctypes.c_int32, *_ctypes_of(self.sig))(run_addr)
        P, I64 = ctypes.c_void_p, ctypes.c_int64
        self._lc = ctypes.CFUNCTYPE(ctypes.c_int32, I64, P, P, P, P)(lc_addr)
        self._keepalive = keepalive

    def link_constants(self, nominal, slots, lc) -> None:
        n = nominal.shape[0]
        for a, dt, shape in ((nominal, np.float64, (n, 5)), (slots, np.int64, (n,)), (lc, np.float64, (n, 6))):
            if not (a.dtype == dt and a.shape == shape and a.flags.c_contiguous):
                raise TypeError(f"link_constants: need a C-contiguous {shape} {np.dtype(dt)} array")
        excp = ctypes.c_void_p()
        code = self._lc(n, nominal.ctypes.data, slots.ctypes.data, lc.ctypes.data, ctypes.byref(excp))
        if code:
            _raise(code, excp)

    def accepts(self, a) -> bool:
        """The object was built for these argument types (names, kinds, dtypes, dimensions)."""
        try:
            return signature(a.named(a.work(1))) == self.sig
        except TypeError:
            return False

    def run(self, a, *, threads: int = 1, chunk: int = 2048) -> None:
        """All rotors of ``a`` (a :class:`~.compiled.KernelArgs`) on ``threads`` Python threads,
        each with its own work set, taking ``chunk`` rotors at a time."""
        N = a.N
        w = max(1, min(int(threads), -(-N // chunk)))
        # one work set per thread, allocated separately (no false sharing); ``keep`` holds every
        # array whose address the calls take until they are done
        keep = [a.named(a.work(1)) for _ in range(w)]
        calls = [_c_values(self.sig, named) for named in keep]
        status = [0] * w
        excs = [ctypes.c_void_p() for _ in range(w)]
        flag = cancel.current()  # set when the run this docking belongs to was stopped
        if w == 1:
            status[0] = self._run(0, N, 0, *calls[0], ctypes.byref(excs[0]))
        else:
            nchunks = -(-N // chunk)
            counter = itertools.count()  # next() is atomic under the GIL: chunks on demand

            stop = []

            def go(t):
                vals = calls[t]
                while status[t] == 0 and not stop and not (flag is not None and flag.is_set()):
                    i = next(counter)
                    if i >= nchunks:
                        return
                    status[t] = self._run(i * chunk, min(N, (i + 1) * chunk), 0, *vals, ctypes.byref(excs[t]))

            ts = [threading.Thread(target=go, args=(t,), daemon=True) for t in range(w)]
            for t in ts:
                t.start()
            try:
                for t in ts:
                    t.join()
            except BaseException:  # e.g. Ctrl-C: no new chunks, and the arrays outlive the running ones
                stop.append(True)
                for t in ts:
                    t.join()
                raise
        del keep
        cancel.check(flag)  # stopped between chunks: the outputs are incomplete, not a result
        for code, excp in zip(status, excs, strict=True):
            if code:
                _raise(code, excp)


# --------------------------------------------------------------------------- load (no numba)

_loaded: dict = {}
_loading = threading.RLock()


def _undefined_symbols(obj: bytes) -> list[str]:
    """Undefined global symbols of an ELF64 little-endian relocatable object."""
    if obj[:4] != b"\x7fELF" or obj[4] != 2 or obj[5] != 1:
        raise ValueError("not an ELF64 little-endian object")
    shoff, = struct.unpack_from("<Q", obj, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", obj, 0x3A)
    secs = [struct.unpack_from("<IIQQQQIIQQ", obj, shoff + i * shentsize) for i in range(shnum)]
    out = []
    for _name, typ, _fl, _addr, off, size, link, _info, _al, entsize in secs:
        if typ != 2:  # SHT_SYMTAB
            continue
        stroff = secs[link][4]
        for j in range(size // entsize):
            st_name, st_info, _other, st_shndx, _v, _s = struct.unpack_from("<IBBHQQ", obj, off + j * entsize)
            if st_shndx == 0 and st_name and (st_info >> 4) in (1, 2):  # undefined, GLOBAL/WEAK
                end = obj.index(b"\0", stroff + st_name)
                out.append(obj[stroff + st_name:end].decode())
    return sorted(set(out))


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
    import llvmlite.binding as ll

    # every symbol the object needs must exist in this process (libm's): MCJIT aborts the
    # process on a symbol it cannot resolve
    proc = ctypes.CDLL(None)
    for name in _undefined_symbols(obj):
        try:
            addr = ctypes.cast(getattr(proc, name), ctypes.c_void_p).value
        except AttributeError:
            return None
        ll.add_symbol(name, addr)  # resolved explicitly, not left to MCJIT's search
    ll.initialize_native_target()
    ll.initialize_native_asmprinter()
    tm = ll.Target.from_triple(meta["tm"]["triple"]).create_target_machine(
        cpu=meta["tm"]["cpu"], features=meta["tm"]["features"], opt=0, reloc="static",
        codemodel="jitdefault", jit=True)
    engine = ll.create_mcjit_compiler(ll.parse_assembly(""), tm)
    objref = ll.ObjectFileRef.from_data(obj)
    engine.add_object_file(objref)
    engine.finalize_object()
    run_addr, lc_addr = engine.get_function_address(_RUN), engine.get_function_address(_LC)
    if not run_addr or not lc_addr:
        return None
    return Kernel(run_addr, lc_addr, meta, (engine, tm, objref))


def load(refresh: bool = False) -> Kernel | None:
    """The ahead-of-time kernel for these sources and this machine, or None (turned off, not
    built, stale, unreadable: never an exception). Loaded once per process and cache folder."""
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

_NRT_STUB = """
target triple = "{triple}"
declare void @abort() noreturn nounwind
define void @NRT_MemInfo_call_dtor(ptr %mi) noreturn nounwind {{
  call void @abort()
  unreachable
}}
"""


def _entry_source(sig) -> str:
    """Python source of the C-ABI entry: raw pointers and shapes to ``carray`` views, then ``run_range``."""
    params, call = ["lo", "hi", "c"], ["lo", "hi", "c"]
    for i, (_name, kind, _dt, ndim) in enumerate(sig):
        if kind == "array":
            dims = [f"a{i}_{d}" for d in range(ndim)]
            params += [f"a{i}_p", *dims]
            call.append(f"carray(a{i}_p, ({', '.join(dims)},))")
        else:
            params.append(f"a{i}")
            call.append(f"a{i} != 0" if kind == "bool" else f"a{i}")
    return (f"def entry({', '.join(params)}):\n"
            f"    run_range({', '.join(call)})\n"
            f"    return 0\n")


def build(sig: list) -> Path:
    """Compile the kernel for argument signature ``sig`` (:func:`signature` of a
    :class:`~.compiled.KernelArgs`) and write it into the cache; returns its folder. Needs numba."""
    import inspect

    import llvmlite.binding as ll
    from llvmlite import ir
    from numba import carray, njit
    from numba import types as nbt
    from numba.core.compiler_lock import global_compiler_lock

    from .numba_kernels import link_constants
    from .numba_lanes import run_range

    params = list(inspect.signature(run_range.py_func).parameters)[3:]
    if [s[0] for s in sig] != params:
        raise TypeError(f"kernel arguments {[s[0] for s in sig]} are not run_range's {params}")
    scalar = {"bool": nbt.int64, "int": nbt.int64, "float": nbt.float64}
    elem = {"float64": nbt.float64, "int64": nbt.int64, "bool": nbt.boolean}
    argtys = [nbt.int64] * 3
    for _name, kind, dt, ndim in sig:
        argtys += [nbt.CPointer(elem[dt])] + [nbt.int64] * ndim if kind == "array" else [scalar[kind]]
    ns = {"carray": carray, "run_range": run_range}
    exec(compile(_entry_source(sig), "<tolerance aot entry>", "exec"), ns)  # noqa: S102 - generated above

    def lc_entry(n, nominal_p, slots_p, lc_p):
        link_constants(carray(nominal_p, (n, 5)), carray(slots_p, (n,)), carray(lc_p, (n, 6)))
        return 0

    k = key()
    with global_compiler_lock:
        compiled = []
        for fn, tys in ((ns["entry"], argtys), (lc_entry, [nbt.int64, nbt.CPointer(nbt.float64),
                                                 nbt.CPointer(nbt.int64), nbt.CPointer(nbt.float64)])):
            d = njit(nbt.int64(*tys), no_cpython_wrapper=True, no_cfunc_wrapper=True)(fn)
            compiled.append(d.overloads[tuple(tys)])
        ctx = compiled[0].target_context
        cg = ctx.codegen()
        lib = cg.create_library("tolerance_aot")
        mod = ir.Module("tolerance_aot_wrappers")
        for cres, cname in zip(compiled, (_RUN, _LC), strict=True):
            fd = cres.fndesc
            callee = ir.Function(mod, ctx.call_conv.get_function_type(fd.restype, fd.argtypes), fd.llvm_func_name)
            # int32 name(<args>..., excinfo_t** exc): 0, or numba's status code with exc set
            wrapty = ir.FunctionType(ir.IntType(32), [ctx.get_value_type(t) for t in fd.argtypes]
                                     + [ir.IntType(8).as_pointer()])
            wrap = ir.Function(mod, wrapty, cname)
            b = ir.IRBuilder(wrap.append_basic_block("entry"))
            status, _ = ctx.call_conv.call_function(b, callee, fd.restype, fd.argtypes, wrap.args[:-1])
            with b.if_then(status.is_error, likely=False):
                b.store(status.excinfoptr, b.bitcast(wrap.args[-1], status.excinfoptr.type.as_pointer()))
            code = status.code if status.code.type.width == 32 else b.trunc(status.code, ir.IntType(32))
            b.ret(b.select(status.is_error, code, ir.Constant(ir.IntType(32), 0)))
            lib.add_linking_library(cres.library)
        lib.add_ir_module(mod)
        lib.finalize()
        final = lib._final_module.clone()
        # NRT_decref's only external call: reachable only when a kernel drops the last reference
        # of a managed array, and the kernel sees unmanaged carray views only
        final.link_in(ll.parse_assembly(_NRT_STUB.format(triple=final.triple)))
        final.verify()
        obj = cg._tm.emit_object(final)  # numba's JIT target machine: what its JIT runs
        tm = {"triple": final.triple, "cpu": cg._get_host_cpu_name(), "features": cg._tm_features}
    meta = {"key": k, "tm": tm, "signature": sig, "entries": [_RUN, _LC],
            "undefined_symbols": _undefined_symbols(obj), "object_sha256": hashlib.sha256(obj).hexdigest(),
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
        sig = signature(a.named(a.work(1)))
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
    atexit.register(_build_quietly, sig)


def _build_quietly(sig) -> None:
    import time

    t0 = time.perf_counter()
    if ANNOUNCE:
        print("note: saving the compiled docking kernel for a faster start of later runs (once)",
              file=sys.stderr, flush=True)
    try:
        build(sig)
    except Exception as e:  # noqa: BLE001 - never fail a finished run for it
        if ANNOUNCE:
            print(f"note: the docking kernel was not saved ({type(e).__name__}: {e})", file=sys.stderr)
    finally:
        _pending.clear()
    if ANNOUNCE and time.perf_counter() - t0 > 5:
        print(f"note: saved in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
