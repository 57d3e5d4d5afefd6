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


def compiler() -> str:
    """The system C compiler ($CC, else cc/gcc); BuildError if there is none."""
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    raise BuildError("no C compiler found (looked for $CC, cc, gcc, clang): install gcc or clang, or run "
                     "simulate/learn with --backend numpy")


def compiler_id(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout.splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        raise BuildError(f"C compiler '{cc}' does not run: install gcc or clang, or run simulate/learn with "
                         f"--backend numpy") from None


def cache_dir() -> Path:
    """User cache directory for compiled libraries ($HELI_SYM_CACHE overrides)."""
    env = os.environ.get("HELI_SYM_CACHE")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("heli-sym"))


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


def _cached_build(root: Path, src: str) -> tuple[Path, str] | None:
    """A verified cached library built from the sources with hash ``src`` and our flags by
    any compiler: (path, compiler identity), or None."""
    for meta in sorted(root.glob("libheli-*.json")) if root.is_dir() else []:
        d = _verified_meta(meta)
        if d is not None and d.get("source") == src and d.get("flags") == list(CFLAGS):
            return meta.with_suffix(".so"), str(d.get("compiler"))
    return None


def _compiler_or_error() -> tuple[str, str] | BuildError:
    """(compiler, its identity), or the BuildError that says why there is none."""
    try:
        cc = compiler()
        return cc, compiler_id(cc)
    except BuildError as exc:
        return exc


def _compile(cc: str, files: list[Path], lib: Path) -> None:
    """Compile the generated closed_loop.c and driver.c into ``lib``, through a file of this
    process renamed into place (atomic: a concurrent reader never sees half a library)."""
    srcs = [str(f) for f in files if f.name in ("closed_loop.c", "driver.c")]
    out_tmp = lib.with_name(f".{lib.stem}.{os.getpid()}.so")
    cmd = [cc, *CFLAGS, "-o", str(out_tmp), *srcs, "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.SubprocessError) as exc:
        raise BuildError(f"C compiler failed to run ({exc}); use --backend numpy") from None
    if proc.returncode != 0:
        out_tmp.unlink(missing_ok=True)
        first = ((proc.stderr or proc.stdout).strip().splitlines() or ["no message"])[0]
        raise BuildError(f"C compilation with {cc} failed (exit status {proc.returncode}: {first}); "
                         f"run simulate/learn with --backend numpy")
    os.replace(out_tmp, lib)


def _record(meta: Path, lib: Path, cid: str, src: str) -> None:
    """Write the metadata that later runs verify the library by (``_verified_meta``)."""
    import json

    from ..io import atomic_write_text

    atomic_write_text(meta, json.dumps({"sha256": _sha256_file(lib), "compiler": cid, "flags": list(CFLAGS),
                                        "source": src}))


def build_library(src_dir: Path | None = None, quiet: bool = True) -> tuple[Path, dict]:
    """Generate (if needed), compile and cache the shared library; return its path and info.

    The cache key is SHA-256 of (generated sources, compiler identity, flags). A library
    whose recorded checksum does not match (corrupt or truncated) is rebuilt. Without a
    compiler, a verified library built earlier from the same sources and flags is used.
    Builds are serialized by a file lock and land by atomic rename, so concurrent runs are safe.
    """
    import tempfile
    import time

    from filelock import FileLock

    found = _compiler_or_error()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="heli-gen-") as tmp:
        files = generate(src_dir or tmp)
        gen_s = time.perf_counter() - t0
        src = source_hash([f for f in files if f.suffix in (".c", ".h")])
        root = cache_dir()
        if isinstance(found, BuildError):
            # no compiler here: a library built earlier from the same sources and flags will do
            hit = _cached_build(root, src)
            if hit is None:
                raise found
            return hit[0], {"key": hit[0].stem[len("libheli-"):], "compiler": hit[1], "flags": list(CFLAGS),
                            "generate_s": gen_s, "compile_s": 0.0, "cached": True, "path": str(hit[0])}
        cc, cid = found
        key = hashlib.sha256((src + cid + " ".join(CFLAGS)).encode()).hexdigest()[:24]
        root.mkdir(parents=True, exist_ok=True)
        lib = root / f"libheli-{key}.so"
        meta = root / f"libheli-{key}.json"
        info = {"key": key, "compiler": cid, "flags": list(CFLAGS), "generate_s": gen_s, "compile_s": 0.0,
                "cached": True, "path": str(lib)}
        with FileLock(str(root / f"libheli-{key}.lock"), timeout=600):
            if _verified_meta(meta) is not None:
                return lib, info
            t1 = time.perf_counter()
            _compile(cc, files, lib)
            _record(meta, lib, cid, src)
            info |= {"compile_s": time.perf_counter() - t1, "cached": False}
            return lib, info
