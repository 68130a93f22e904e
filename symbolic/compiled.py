"""CasADi Functions compiled to C once and called through ctypes.

A CasADi ``Function`` called from Python costs about 25 microseconds of argument
conversion, more than the whole step map takes in C.  Here the Function is written
out with CasADi's code generator, compiled with the system C compiler into a
shared library kept in a cache folder keyed by the hash of the generated source,
and called through preallocated ctypes pointer arrays (about 1 microsecond).

``SWINGLEG_CFLAGS`` replaces the compiler flags (default :data:`DEFAULT_CFLAGS`).
Without a C compiler (or with ``SWINGLEG_NO_COMPILE=1``) the same interface
falls back to CasADi's own virtual machine, which gives identical numbers, only
slower.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def cache_dir() -> Path:
    """Folder of compiled step maps: ``$SWINGLEG_CACHE`` or ``~/.cache/swingleg``."""
    root = os.environ.get("SWINGLEG_CACHE") or Path.home() / ".cache" / "swingleg"
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


# -march=native: about 17 % faster step maps; no FMA contraction, so that the numbers
# stay bit-identical to a portable build and to CasADi's virtual machine (GCC never reorders
# arithmetic without it); no SLP vectorization, because GCC 12's SLP vectorizer fuses a*b+-c
# pairs into vfmaddsub/vfmsubadd (one rounding) despite -ffp-contract=off: it did so in the
# co-simulation's steps, 1.4e-14 off the graph's numbers (costing the compiled work 2 to 4 %);
# no semantic interposition, because CasADi's helpers (casadi_sq, casadi_fmin) are exported
# functions, which -fPIC otherwise calls through the PLT: 132 calls of x*x in a set's step,
# each spilling every live xmm register. Bound locally they inline (about 12 % less work, the
# same operations)
DEFAULT_CFLAGS = "-O2 -march=native -ffp-contract=off -fno-tree-slp-vectorize -fno-semantic-interposition"


def _cflags() -> list:
    return os.environ.get("SWINGLEG_CFLAGS", DEFAULT_CFLAGS).split()


def _cpu() -> bytes:
    """What a -march=native library is tied to (a shared cache may serve other machines)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor().encode()
    return "".join(sorted({ln for ln in lines if ln.startswith(("model name", "flags"))})).encode()


def _compiler() -> str | None:
    if os.environ.get("SWINGLEG_NO_COMPILE"):
        return None
    return shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")


def dense(function: ca.Function) -> ca.Function:
    """The same Function with dense inputs and outputs (generated C stores only nonzeros)."""
    if all(function.sparsity_in(i).is_dense() for i in range(function.n_in())) and all(
        function.sparsity_out(i).is_dense() for i in range(function.n_out())
    ):
        return function
    args = [ca.MX.sym(function.name_in(i), *function.size_in(i)) for i in range(function.n_in())]
    outs = function.call(args)
    return ca.Function(function.name(), args, [ca.densify(o) for o in outs], function.name_in(), function.name_out())


def saved_functions(name: str, key: bytes, build) -> list:
    """The Functions ``build()`` returns, built once and loaded from the cache after that.

    Building a large expression graph in Python costs far more than reading it back: the
    seven-link walker's step and start take 0.8 s to build and 0.04 s to load, and every new
    process (a Dask worker, a command) used to build them again.  ``key`` must cover what the
    graph depends on besides the ``symbolic`` package's own sources, which the file name's
    hash covers too, with CasADi's version: the model's Functions serialized, for one.  A file
    that cannot be read back is built again (with a warning)."""
    digest = hashlib.sha256(key + _package_sources() + ca.__version__.encode()).hexdigest()[:16]
    path = cache_dir() / f"{name}_{digest}.casadi"
    if path.exists():
        try:
            return list(ca.StringDeserializer(path.read_text()).unpack())
        except Exception as exc:  # a damaged or partial file from elsewhere: never trusted
            warnings.warn(f"{path} could not be read back ({exc}); building it again", stacklevel=2)
    functions = list(build())
    packed = ca.StringSerializer()
    packed.pack(functions)
    partial = path.with_suffix(f".{os.getpid()}.tmp")
    partial.write_text(packed.encode())
    os.replace(partial, path)  # atomic: another process never reads half a file
    return functions


@functools.lru_cache(maxsize=None)
def _package_sources() -> bytes:
    """The ``symbolic`` package's Python sources, hashed (what builds every saved graph)."""
    digest = hashlib.sha256()
    for source in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(source.name.encode() + source.read_bytes())
    return digest.digest()


def compile_library(functions, name: str, sources=()) -> dict:
    """Compile several Functions into one shared library; return ``{name: CompiledFunction}``.

    ``sources``: paths of hand-written C files compiled into the same library, which may
    call the generated Functions by name (``CompiledFunction.library`` reaches their own
    exported symbols), and the headers they include (``.h``, not compiled on their own);
    the cache key covers their text too."""
    functions = [dense(f) for f in functions]
    lib = None
    compiler = _compiler()
    if compiler is not None:
        lib = _build(functions, name, compiler, tuple(Path(s) for s in sources))
    return {f.name(): CompiledFunction(f, _lib=lib) for f in functions}


def _build(functions, name, compiler, sources=()):
    with tempfile.TemporaryDirectory() as tmp:
        target, generated = _generate(functions, name, compiler, sources, tmp)
        if not target.exists():
            _gcc(compiler, name, generated, sources, target)
    return ctypes.CDLL(str(target))


def generate_source(functions, name: str, folder) -> Path:
    """The C of the (dense) Functions ``functions`` generated into ``folder``: ``folder/name.c``."""
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions:
        cg.add(f)
    cg.generate(str(folder) + os.sep)
    return Path(folder, f"{name}.c")


def _generate(functions, name, compiler, sources, folder) -> tuple:
    """The C generated into ``folder`` and the cached library it compiles to: ``(target, source)``."""
    generated = generate_source(functions, name, folder)
    source = generated.read_bytes() + b"".join(s.read_bytes() for s in sources)
    flags = " ".join(_cflags()).encode()
    digest = hashlib.sha256(source + compiler.encode() + flags + _cpu()).hexdigest()[:16]
    return cache_dir() / f"{name}_{digest}.so", generated


def _gcc_command(compiler, generated, sources, output) -> list:
    compiled = [str(s) for s in sources if s.suffix != ".h"]
    return [compiler, *_cflags(), "-fPIC", "-shared", str(generated), *compiled, "-o", str(output), "-lm"]


def _gcc(compiler, name, generated, sources, target):
    partial = target.with_suffix(f".{os.getpid()}.tmp")
    done = subprocess.run(_gcc_command(compiler, generated, sources, partial), capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"compiling {name} failed:\n{done.stderr[-2000:]}")
    os.replace(partial, target)  # atomic: parallel processes never load half a file


def compile_library_later(
    make_functions, name: str, key: bytes, placeholders, background: bool = True, generator=None, compile=True
) -> "Later | None":
    """:func:`compile_library` with the compiler run in the background: a :class:`Later`
    whose ``done()`` tells whether the compile has ended and whose ``result()`` loads the
    library, the ``{name: CompiledFunction}`` (raising RuntimeError with the compiler's
    message where it failed).  Done at once when the library is cached or there is no compiler.

    ``key`` determines the Functions ``make_functions()`` returns and names the cached
    library, so that a cached one loads without them being built (CasADi's expansion and
    code generation cost more than the load): its CompiledFunctions then hold
    ``placeholders``, Functions of the same names and sizes.  The compiler runs niced as a
    process of its own, one at a time across every process that shares the cache (a lock
    file in it), so that the caller keeps the machine's other core and a run that ends first
    still fills the cache; with ``background=False`` it runs now, in this process's turn.
    ``generator(folder)``, where given, writes what a command needs into ``folder`` and returns
    that command, which generates the C of ``make_functions()`` there (:func:`generate_source`),
    so that the background process builds the Functions too, not the caller.  With
    ``compile=False`` a library that is not in the cache is not compiled, and None is returned
    (the caller keeps its Functions on CasADi's virtual machine)."""
    compiler = _compiler()
    if compiler is None:
        return Later(lambda: {f.name(): CompiledFunction(f, _lib=None) for f in make_functions()})
    flags = " ".join(_cflags()).encode()
    digest = hashlib.sha256(key + compiler.encode() + flags + _cpu() + ca.__version__.encode()).hexdigest()[:16]
    target = cache_dir() / f"{name}_{digest}.so"

    def load():
        lib = ctypes.CDLL(str(target))
        return {f.name(): CompiledFunction(f, _lib=lib) for f in placeholders}

    if target.exists():
        return Later(load)
    if not compile:
        return None
    if not background or shutil.which("flock") is None:  # now (no queue to wait in without flock)
        functions = [dense(f) for f in make_functions()]
        try:
            with tempfile.TemporaryDirectory() as folder:
                _gcc(compiler, name, _generate(functions, name, compiler, (), folder)[1], (), target)
        except RuntimeError as exc:  # raised by result(), as a background compile's failure is
            failure = exc

            def failed():
                raise failure

            return Later(failed)
        return Later(load)
    folder = Path(tempfile.mkdtemp(prefix=f"{name}_", dir=cache_dir()))
    partial, log = folder / "library.so", folder / "compiler.log"

    def q(*words):
        return " ".join(shlex.quote(str(w)) for w in words)

    if generator is None:
        generated, generate = generate_source([dense(f) for f in make_functions()], name, folder), "true"
    else:
        generated, generate = folder / f"{name}.c", q(*generator(folder))
    # another process may have compiled it while this one waited for the lock; the rename is
    # atomic (no process loads half a file); a failure leaves the folder with the log
    script = (
        f"if [ ! -e {q(target)} ]; then {generate} 2>{q(log)} && "
        f"{q(*_gcc_command(compiler, generated, (), partial))} 2>>{q(log)} "
        f"&& mv -f {q(partial, target)}; fi && rm -rf {q(folder)}"
    )
    # the generator imports this package as the caller does
    paths = [str(Path(__file__).resolve().parent.parent), os.environ.get("PYTHONPATH", "")]
    nice = ["nice", "-n", "10"] if shutil.which("nice") else []
    process = subprocess.Popen(
        ["flock", str(cache_dir() / ".compiling.lock"), *nice, "sh", "-c", script],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in paths if p)),
        start_new_session=True,  # outlives this process: a run that ends first still fills the cache
    )

    def ended() -> bool:
        return process.poll() is not None

    def finish():
        if not target.exists():
            message = log.read_text(errors="replace")[-2000:] if log.exists() else "no compiler output"
            shutil.rmtree(folder, ignore_errors=True)
            raise RuntimeError(f"compiling {name} in the background failed:\n{message}")
        return load()

    return Later(finish, ended)


class Later:
    """A library that :func:`compile_library_later` compiles: ``done()`` whether its compile
    has ended, ``result()`` (waiting for that) the ``{name: CompiledFunction}`` it loads."""

    def __init__(self, load, ended=None):
        self._load, self._ended, self._result = load, ended, None

    def done(self) -> bool:
        return self._result is not None or self._ended is None or self._ended()

    def result(self) -> dict:
        if self._result is None:
            while not self.done():
                time.sleep(0.01)
            self._result = self._load()
        return self._result


class CompiledFunction:
    """A CasADi Function evaluated from compiled C.

    Calling the object with one array per input returns a tuple with, per output,
    a float (1x1), a 1-D array (a column) or a 2-D array; arrays are fresh copies.

    Parameters
    ----------
    function : casadi.Function
        Dense inputs and outputs only (every input is read as a flat column-major
        vector of ``numel`` doubles).
    """

    def __init__(self, function: ca.Function, _lib=None):
        function = dense(function)
        self.function = function
        self.name = function.name()
        self._in_sizes = [function.size_in(i) for i in range(function.n_in())]
        self._out_sizes = [function.size_out(i) for i in range(function.n_out())]
        self._lib = _lib
        if _lib is None and _compiler() is not None:
            self._lib = _build([function], self.name, _compiler())
        if self._lib is not None:
            self._prepare_buffers()

    def _prepare_buffers(self):
        lib = self._lib
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(lib, f"{self.name}_work")(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (s.value for s in sizes)
        self._in_bufs = [np.zeros(r * c) for r, c in self._in_sizes]
        self._out_bufs = [np.zeros(r * c) for r, c in self._out_sizes]
        self._arg = (_DOUBLE_P * n_arg)(*[b.ctypes.data_as(_DOUBLE_P) for b in self._in_bufs])
        self._res = (_DOUBLE_P * n_res)(*[b.ctypes.data_as(_DOUBLE_P) for b in self._out_bufs])
        self._iw = (ctypes.c_longlong * max(n_iw, 1))()
        self._w = (ctypes.c_double * max(n_w, 1))()
        self._call = getattr(lib, self.name)
        self._call.restype = ctypes.c_int

    @property
    def library(self):
        """The shared library (a ``ctypes.CDLL``) the calls go to, None on the CasADi fallback."""
        return self._lib

    @property
    def compiled(self) -> bool:
        """True when calls go to compiled C, False on the CasADi fallback."""
        return self._lib is not None

    # -- calling --------------------------------------------------------------
    def __call__(self, *args):
        if len(args) != len(self._in_sizes):
            raise TypeError(f"{self.name} takes {len(self._in_sizes)} inputs, got {len(args)}")
        if self._lib is None:
            shaped = [np.asarray(a, dtype=float).reshape(s, order="F") for a, s in zip(args, self._in_sizes)]
            out = self.function(*shaped)
            out = out if isinstance(out, tuple) else (out,)
            return tuple(
                self._shape(np.array(o, dtype=float).ravel(order="F"), s) for o, s in zip(out, self._out_sizes)
            )
        for buf, a, size in zip(self._in_bufs, args, self._in_sizes):
            if size[1] == 1:  # scalars and columns: no reordering needed
                buf[:] = a
            else:
                buf[:] = np.ravel(a, order="F")
        if self._call(self._arg, self._res, self._iw, self._w, 0) != 0:
            raise RuntimeError(f"{self.name} returned an error code")
        return tuple(self._shape(b, s) for b, s in zip(self._out_bufs, self._out_sizes))

    def call_flat(self, *args) -> np.ndarray:
        """The first output as a fresh flat array, for inputs that are flat vectors already
        (the hot loop of the seven-link mechanics: no shape handling, no tuple)."""
        if self._lib is None:
            return np.array(self(*args)[0], dtype=float).ravel(order="F")
        for buf, a in zip(self._in_bufs, args):
            buf[:] = a
        if self._call(self._arg, self._res, self._iw, self._w, 0) != 0:
            raise RuntimeError(f"{self.name} returned an error code")
        return self._out_bufs[0].copy()

    def bind(self, inputs, outputs):
        """A call without arguments that evaluates the Function on the arrays ``inputs`` (one
        flat float64 array per input) into ``outputs`` (one per output), in place.

        The pointers are taken once, so a call copies nothing in or out (for a loop that
        refills its inputs in place every millisecond).  The arrays must stay alive and
        contiguous as long as the call is used."""
        inputs, outputs = list(inputs), list(outputs)
        for arrays, sizes, kind in ((inputs, self._in_sizes, "input"), (outputs, self._out_sizes, "output")):
            if len(arrays) != len(sizes):
                raise TypeError(f"{self.name} has {len(sizes)} {kind}s, got {len(arrays)} arrays")
            for a, (r, c) in zip(arrays, sizes):
                if a.dtype != np.float64 or not a.flags.c_contiguous or a.size != r * c:
                    raise ValueError(f"{self.name}: each {kind} must be a contiguous float64 array of its size")
        if self._lib is None:

            def evaluate():
                for o, value in zip(outputs, self(*inputs)):
                    o[:] = np.ravel(value, order="F")

            return evaluate
        lib = self._lib
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(lib, f"{self.name}_work")(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (s.value for s in sizes)
        arg = (_DOUBLE_P * n_arg)(*[a.ctypes.data_as(_DOUBLE_P) for a in inputs])
        res = (_DOUBLE_P * n_res)(*[a.ctypes.data_as(_DOUBLE_P) for a in outputs])
        iw, w = (ctypes.c_longlong * max(n_iw, 1))(), (ctypes.c_double * max(n_w, 1))()
        call, name = self._call, self.name

        def evaluate():
            if call(arg, res, iw, w, 0) != 0:
                raise RuntimeError(f"{name} returned an error code")

        # the arrays must outlive the pointers taken to them
        evaluate.arrays = (inputs, outputs, arg, res, iw, w)
        return evaluate

    @staticmethod
    def _shape(flat, size):
        """1x1 -> float, column -> 1-D copy, matrix -> 2-D copy."""
        if size == (1, 1):
            return float(flat[0])
        if size[1] == 1:
            return flat.copy()
        return flat.reshape(size, order="F").copy()
