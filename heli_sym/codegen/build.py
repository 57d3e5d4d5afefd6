"""Compiling the generated sources into a shared library, cached by content hash: the compiler
and its flags, the cache directory, and the checks that a cached library is the one recorded.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
from pathlib import Path

from ..errors import BuildError
from .emit import generate


def source_hash(files: list[Path]) -> str:
    """SHA-256 over the generated sources (names and contents)."""
    h = hashlib.sha256()
    for f in sorted(files, key=lambda p: p.name):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


# -ffp-contract=fast: fused multiply-adds (ISO C mode turns them off); -fopenmp-simd: the
# driver's "omp simd" max reductions vectorize (no threads, no OpenMP runtime); on x86-64, 512-bit
# vectors where the CPU has them (measured 9 % faster per step than the 256-bit default). Not
# -fno-semantic-interposition: it lets gcc inline the exported kernels into the step, and libm's
# tanh (SSE code) then ran about 4x slower per call (perf): 15.6 against 13.5 us an attempt.
# -fno-math-errno -fno-trapping-math: nothing here reads errno or traps on floating-point
# exceptions (NaN is tested for explicitly), and gcc may then if-convert and inline more
# (1.3-1.8 % an attempt, docs/integration.md).
CFLAGS = ("-O3", "-march=native", "-fPIC", "-shared", "-std=c99", "-ffp-contract=fast", "-fopenmp-simd",
          "-fno-math-errno", "-fno-trapping-math",
          *(("-mprefer-vector-width=512",) if platform.machine().lower() in ("x86_64", "amd64") else ()))


def compiler_command() -> list[str]:
    """The C compiler as a command: ``$CC`` if set (its first word the compiler, a name on PATH
    or a path, the rest extra arguments, as make reads it), else the first of cc, gcc, clang on
    PATH. BuildError if ``$CC`` names no executable, or if there is no compiler at all."""
    import shlex

    env = os.environ.get("CC", "").strip()
    if env:
        try:
            words = shlex.split(env)
        except ValueError as exc:
            raise BuildError(f"CC={env!r}: cannot be read as a command ({exc}); set CC to a compiler such as gcc "
                             f"or unset it") from None
        found = shutil.which(words[0]) if words else None
        if found is None:
            raise BuildError(f"CC={env!r}: no such compiler ('{words[0]}' is not an executable file or not on PATH); "
                             f"set CC to a compiler such as gcc or clang, or unset it")
        return [found, *words[1:]]
    for cand in ("cc", "gcc", "clang"):
        if shutil.which(cand):
            return [shutil.which(cand)]
    raise BuildError("no C compiler found (looked for $CC, cc, gcc, clang): install gcc or clang, or run "
                     "simulate/learn with --backend numpy")


def compiler() -> str:
    """The path of the system C compiler (``compiler_command()``'s first word)."""
    return compiler_command()[0]


def compiler_id(cc: str | list[str]) -> str:
    """The compiler's identity (the first line of ``--version``, and the extra arguments of $CC)."""
    cmd = [cc] if isinstance(cc, str) else list(cc)
    try:
        first = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=30).stdout.splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        raise BuildError(f"C compiler '{' '.join(cmd)}' does not run: install gcc or clang, or run simulate/learn "
                         f"with --backend numpy") from None
    return " ".join([first, *cmd[1:]])


def cache_dir() -> Path:
    """The cache directory of compiled libraries: ``$HELI_SYM_CACHE``, else the user cache
    directory. If it cannot be written, ``build_library`` falls back to
    :func:`fallback_cache_dir` (and points ``$HELI_SYM_CACHE`` there)."""
    env = os.environ.get("HELI_SYM_CACHE")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("heli-sym"))


def fallback_cache_dir() -> Path:
    """The per-user temporary cache used when :func:`cache_dir` is not writable."""
    import tempfile

    uid = os.getuid() if hasattr(os, "getuid") else os.environ.get("USERNAME", "user")
    return Path(tempfile.gettempdir()) / f"heli-sym-cache-{uid}"


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _verified_meta(meta: Path) -> dict | None:
    """The metadata of a cached library if its recorded checksum matches the library beside it
    (``libheli-<key>.so``), else None (missing, corrupt or truncated)."""
    import json

    try:
        d = json.loads(meta.read_text())
        return d if isinstance(d, dict) and d.get("sha256") == _sha256_file(meta.with_suffix(".so")) else None
    except (ValueError, OSError):
        return None


def _cached_build(root: Path, src: str, stem: str = "heli") -> tuple[Path, str] | None:
    """A verified cached library ``lib<stem>-*`` built from the sources with hash ``src`` and our
    flags by any compiler: (path, compiler identity), or None."""
    for meta in sorted(root.glob(f"lib{stem}-*.json")) if root.is_dir() else []:
        d = _verified_meta(meta)
        if d is not None and d.get("source") == src and d.get("flags") == list(CFLAGS):
            return meta.with_suffix(".so"), str(d.get("compiler"))
    return None


def _compiler_or_error() -> tuple[list[str], str] | BuildError:
    """(compiler command, its identity), or the BuildError that says why there is none. A $CC
    that names no executable is raised at once: it was asked for, so it is not ignored."""
    try:
        cc = compiler_command()
        return cc, compiler_id(cc)
    except BuildError as exc:
        if os.environ.get("CC", "").strip():
            raise
        return exc


def _compile(cc: list[str], files: list[Path], lib: Path) -> None:
    """Compile the C files ``files`` into ``lib``, through a file of this process renamed into
    place (atomic: a concurrent reader never sees half a library)."""
    srcs = [str(f) for f in files]
    out_tmp = lib.with_name(f".{lib.stem}.{os.getpid()}.so")
    cmd = [*cc, *CFLAGS, "-o", str(out_tmp), *srcs, "-lm"]
    name = " ".join(cc)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    except (OSError, subprocess.SubprocessError) as exc:
        out_tmp.unlink(missing_ok=True)
        raise BuildError(f"C compiler {name} failed to run ({exc}); use --backend numpy") from None
    if proc.returncode != 0:
        out_tmp.unlink(missing_ok=True)
        first = ((proc.stderr or proc.stdout).strip().splitlines() or ["no message"])[0]
        raise BuildError(f"C compilation with {name} failed (exit status {proc.returncode}: {first}); "
                         f"run simulate/learn with --backend numpy")
    os.replace(out_tmp, lib)


def _record(meta: Path, lib: Path, cid: str, src: str) -> None:
    """Write the metadata that later runs verify the library by (``_verified_meta``)."""
    import json

    from ..io import atomic_write_text

    atomic_write_text(meta, json.dumps({"sha256": _sha256_file(lib), "compiler": cid, "flags": list(CFLAGS),
                                        "source": src}))


class _NotWritable(Exception):
    """The cache directory cannot take a lock file or a library (the reason in args[0])."""


def _writable(root: Path) -> bool:
    """Whether ``root`` is, or could be made, a directory this process can write."""
    p = root
    while not p.exists() and p != p.parent:
        p = p.parent
    return p.is_dir() and os.access(p, os.W_OK | os.X_OK)


def _own_fallback() -> Path | None:
    """:func:`fallback_cache_dir` if it is a directory of this user, else None: in the shared
    temporary directory another user could have made it, and ctypes would load its library."""
    fb = fallback_cache_dir()
    try:
        return fb if fb.is_dir() and (not hasattr(os, "getuid") or fb.stat().st_uid == os.getuid()) else None
    except OSError:
        return None


def _reason(root: Path, exc: OSError) -> str:
    if root.exists() and not root.is_dir():
        return "not a directory"
    return exc.strerror or type(exc).__name__


def _build_in(root: Path, key: str, cc: list[str], cid: str, src: str, files: list[Path], info: dict,
              stem: str = "heli") -> Path:
    """The library ``lib<stem>-<key>`` in ``root``: taken if verified, else compiled there from the
    C files ``files`` under the file lock (builds serialized, landing by atomic rename).
    _NotWritable if ``root`` cannot be written."""
    import time

    from filelock import FileLock, Timeout

    lib, meta = root / f"lib{stem}-{key}.so", root / f"lib{stem}-{key}.json"
    if _verified_meta(meta) is not None:
        return lib   # a valid library: used as it is, read-only, without a lock
    try:
        root.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(root / f"lib{stem}-{key}.lock"), timeout=600)
        lock.acquire()
    except Timeout:
        raise BuildError(f"another build has held the lock {root / f'lib{stem}-{key}.lock'} for 600 s; "
                         f"remove it if no heli-sym build is running") from None
    except OSError as exc:
        raise _NotWritable(_reason(root, exc)) from None
    try:
        if _verified_meta(meta) is not None:
            return lib
        t1 = time.perf_counter()
        try:
            _compile(cc, files, lib)
            _record(meta, lib, cid, src)
        except OSError as exc:
            raise _NotWritable(_reason(root, exc)) from None
        info |= {"compile_s": time.perf_counter() - t1, "cached": False}
        return lib
    finally:
        lock.release()


def _use_fallback(root: Path, reason: str) -> Path:
    """Switch this process, and the processes it starts, to the per-user temporary cache; one
    note on stderr. BuildError if that cannot be made either."""
    import sys

    fb = fallback_cache_dir()
    try:
        fb.mkdir(mode=0o700, parents=True, exist_ok=True)
        if _own_fallback() is None:
            raise BuildError(f"cache {root} is not writable ({reason}), and the temporary cache {fb} belongs to "
                             f"another user; set HELI_SYM_CACHE to a writable directory")
    except OSError as exc:
        raise BuildError(f"cache {root} is not writable ({reason}), nor is the temporary cache {fb} "
                         f"({exc.strerror or exc}); set HELI_SYM_CACHE to a writable directory") from None
    print(f"heli-sym: note: cache {root} is not writable ({reason}); using {fb}", file=sys.stderr)
    os.environ["HELI_SYM_CACHE"] = str(fb)   # sweep workers and process pools inherit it
    return fb


def build_library(spec=None, src_dir: Path | None = None) -> tuple[Path, dict]:
    """Generate, compile and cache the shared library of a network specification (a
    ``NetworkSpec``; default: the default configuration's); return its path and info.

    The cache key is SHA-256 of (generated sources, compiler identity, flags). A library
    whose recorded checksum does not match (corrupt or truncated) is rebuilt. Without a
    compiler, a verified library built earlier from the same sources and flags is used.
    Builds are serialized by a file lock and land by atomic rename, so concurrent runs are safe.
    A verified library is used without a lock, so a read-only cache serves; a cache that must
    be written and cannot be falls back to :func:`fallback_cache_dir` with one note on stderr.
    """
    import tempfile
    import time

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="heli-gen-") as tmp:
        files = generate(src_dir or tmp, spec)
        gen_s = time.perf_counter() - t0
        lib, info = cached_library(files, "heli", [f for f in files if f.name in ("closed_loop.c", "driver.c")])
        return lib, {**info, "generate_s": gen_s}


def cached_library(files: list[Path], stem: str, compile_files: list[Path] | None = None) -> tuple[Path, dict]:
    """Compile generated sources into the cached shared library ``lib<stem>-<key>.so``; return
    its path and info (``key``, ``compiler``, ``flags``, ``compile_s``, ``cached``, ``path``).

    ``files``: the sources (their ``.c`` and ``.h`` make the key, with the compiler's identity and
    the flags); ``compile_files``: the C files compiled (default every ``.c`` of ``files``). A
    library whose recorded checksum does not match (corrupt or truncated) is rebuilt. Without a
    compiler, a verified library built earlier from the same sources and flags is used. Builds
    are serialized by a file lock and land by atomic rename, so concurrent runs are safe. A
    verified library is used without a lock, so a read-only cache serves; a cache that must be
    written and cannot be falls back to :func:`fallback_cache_dir` with one note on stderr.
    """
    found = _compiler_or_error()
    files = [Path(f) for f in files]
    c_files = [Path(f) for f in compile_files] if compile_files is not None else [f for f in files if f.suffix == ".c"]
    src = source_hash([f for f in files if f.suffix in (".c", ".h")])
    root = cache_dir()
    if isinstance(found, BuildError):
        # no compiler here: a library built earlier from the same sources and flags will do
        fb = None if _writable(root) else _own_fallback()   # the fallback only where a build would go
        hit = _cached_build(root, src, stem) or (_cached_build(fb, src, stem) if fb is not None else None)
        if hit is None:
            raise found
        return hit[0], {"key": hit[0].stem[len(f"lib{stem}-"):], "compiler": hit[1], "flags": list(CFLAGS),
                        "compile_s": 0.0, "cached": True, "path": str(hit[0])}
    cc, cid = found
    key = hashlib.sha256((src + cid + " ".join(CFLAGS)).encode()).hexdigest()[:24]
    info = {"key": key, "compiler": cid, "flags": list(CFLAGS), "compile_s": 0.0, "cached": True}
    try:
        lib = _build_in(root, key, cc, cid, src, c_files, info, stem)
    except _NotWritable as exc:
        fb = _use_fallback(root, exc.args[0])
        try:
            lib = _build_in(fb, key, cc, cid, src, c_files, info, stem)
        except _NotWritable as exc2:
            raise BuildError(f"cache {root} is not writable, nor is the temporary cache {fb} ({exc2.args[0]}); "
                             f"set HELI_SYM_CACHE to a writable directory") from None
    info["path"] = str(lib)
    return lib, info
