"""Environment checks behind ``morph-warp doctor``: versions, devices, Warp kernel cache, asset checksums.

The bundled assets (``morph_warp.assets``) carry ``CHECKSUMS.sha256``, one line per file in
``sha256sum`` format (``<64 hex digits>  <path relative to the asset directory, '/'-separated>``),
sorted by path. It lists every file under the asset directory except ``__init__.py``, anything
inside ``__pycache__`` and the checksum file itself; ``scripts/update_checksums.py`` writes it.
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path

CHECKSUM_FILE = "CHECKSUMS.sha256"

# distributions whose versions the report lists (all are runtime dependencies of morph-warp)
DISTRIBUTIONS = (
    "morph-warp",
    "numpy",
    "torch",
    "warp-lang",
    "newton",
    "mujoco",
    "mujoco-warp",
    "rerun-sdk",
    "usd-core",
)


@dataclass
class DoctorReport:
    """What ``morph-warp doctor`` found.

    Attributes:
        versions: distribution name -> installed version ("python" -> interpreter version);
            ``None`` where not installed.
        devices: ``{"torch": {"cuda_available", "cuda_devices"}, "warp": {"devices", "cuda_devices", "cuda_driver"}}``
            (device names as strings; empty lists where none; ``cuda_driver`` False where Warp found no NVIDIA driver).
        kernel_cache: ``{"path", "files", "bytes"}`` of Warp's kernel cache directory.
        assets: ``{"path", "files_checked"}`` of the bundled asset directory.
        failures: one line per failing check; empty when everything passed.
    """

    versions: dict = field(default_factory=dict)
    devices: dict = field(default_factory=dict)
    kernel_cache: dict = field(default_factory=dict)
    assets: dict = field(default_factory=dict)
    failures: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures

    def to_dict(self) -> dict:
        return {**asdict(self), "ok": self.ok}


def default_asset_dir() -> Path:
    """The installed ``morph_warp.assets`` directory."""
    from morph_warp.assets import asset_path

    return asset_path(".").resolve()


def asset_files(asset_dir) -> list[str]:
    """Paths (relative, '/'-separated, sorted) of the files the checksum file covers in ``asset_dir``."""
    root = Path(asset_dir)
    out = []
    for p in root.rglob("*"):
        rel = p.relative_to(root)
        if not p.is_file() or "__pycache__" in rel.parts or rel.as_posix() in ("__init__.py", CHECKSUM_FILE):
            continue
        out.append(rel.as_posix())
    return sorted(out)


def sha256_file(path) -> str:
    """Hex sha256 digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def compute_checksums(asset_dir) -> dict[str, str]:
    """``{relative path: sha256 hex}`` of every covered file in ``asset_dir`` (see module docstring)."""
    root = Path(asset_dir)
    return {rel: sha256_file(root / rel) for rel in asset_files(root)}


def format_checksums(checksums: dict[str, str]) -> str:
    """The text of a checksum file (``sha256sum`` format, sorted by path, trailing newline)."""
    return "".join(f"{digest}  {rel}\n" for rel, digest in sorted(checksums.items()))


def parse_checksums(text: str) -> dict[str, str]:
    """Parse checksum-file text into ``{relative path: sha256 hex}``.

    Raises:
        ValueError: a line that is not ``<64 hex>  <path>``, or a path listed twice.
    """
    out: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        digest, sep, rel = line.partition("  ")
        if not sep or len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest) or not rel:
            raise ValueError(f"line {number} is not '<sha256>  <path>'")
        if rel in out:
            raise ValueError(f"line {number} lists {rel} a second time")
        out[rel] = digest
    return out


def check_assets(asset_dir) -> list[str]:
    """Verify ``asset_dir`` against its ``CHECKSUMS.sha256``.

    Args:
        asset_dir: a directory laid out like ``morph_warp.assets``.

    Returns:
        One line per problem (missing or unreadable checksum file, a listed file missing, a digest
        mismatch, a covered file not listed); empty when all files match.
    """
    root = Path(asset_dir)
    sums = root / CHECKSUM_FILE
    try:
        expected = parse_checksums(sums.read_text(encoding="utf-8"))
    except OSError as err:
        return [f"assets: cannot read {sums} ({err.strerror or err})"]
    except (ValueError, UnicodeDecodeError) as err:
        return [f"assets: {sums} is malformed ({err})"]
    problems = []
    for rel, digest in sorted(expected.items()):
        path = root / rel
        if not path.is_file():
            problems.append(f"assets: {rel} is missing (listed in {CHECKSUM_FILE})")
            continue
        actual = sha256_file(path)
        if actual != digest:
            problems.append(f"assets: {rel} checksum mismatch (expected {digest[:12]}..., got {actual[:12]}...)")
    for rel in asset_files(root):
        if rel not in expected:
            problems.append(f"assets: {rel} is not listed in {CHECKSUM_FILE} (run scripts/update_checksums.py)")
    return problems


def installed_versions() -> dict[str, str | None]:
    """``{"python": "3.11.x", distribution: version or None}`` for ``DISTRIBUTIONS``."""
    out: dict[str, str | None] = {"python": sys.version.split()[0]}
    for name in DISTRIBUTIONS:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def torch_devices() -> dict:
    """``{"cuda_available": bool, "cuda_devices": [names]}`` as torch sees them."""
    import torch

    available = bool(torch.cuda.is_available())
    names = [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())] if available else []
    return {"cuda_available": available, "cuda_devices": names}


def warp_devices_and_cache() -> tuple[dict, dict]:
    """Initialise Warp (quietly) and return its devices and its kernel cache directory.

    Returns:
        ``({"devices": ["cpu", "cuda:0 (NVIDIA H100 ...)", ...], "cuda_devices": [...], "cuda_driver": bool},
        {"path": str, "files": int, "bytes": int})``.
    """
    import warp as wp

    from morph_warp.kernels.runtime import NO_CUDA_DRIVER_LINE, call_dropping_stderr_lines, cuda_driver_found

    level = wp.config.log_level
    wp.config.log_level = max(level, wp.LOG_WARNING)  # no start-up banner: the report lists the same
    try:
        call_dropping_stderr_lines(wp.init, NO_CUDA_DRIVER_LINE)  # the report says it: "no CUDA driver"
    finally:
        wp.config.log_level = level
    devices = [_device_label(d) for d in wp.get_devices()]
    cuda = [_device_label(d) for d in wp.get_cuda_devices()]
    driver = cuda_driver_found()
    cache = Path(wp.config.kernel_cache_dir)
    files = 0
    size = 0
    if cache.is_dir():
        for p in cache.rglob("*"):
            if p.is_file():
                files += 1
                size += p.stat().st_size
    return ({"devices": devices, "cuda_devices": cuda, "cuda_driver": driver},
            {"path": str(cache), "files": files, "bytes": size})


def _device_label(device) -> str:
    alias = str(device.alias)
    return alias if device.is_cpu else f"{alias} ({device.name})"


def run_doctor(asset_dir=None) -> DoctorReport:
    """Run every check.

    Args:
        asset_dir: the asset directory to verify (default: the installed ``morph_warp.assets``).

    Returns:
        A DoctorReport; ``report.failures`` holds one line per failing check (a runtime dependency
        not installed, torch or Warp failing to import or initialise, an asset checksum problem).
    """
    report = DoctorReport()
    report.versions = installed_versions()
    for name, version in report.versions.items():
        if version is None:
            report.failures.append(f"versions: {name} is not installed")
    try:
        report.devices["torch"] = torch_devices()
    except Exception as err:  # a broken torch install must be reported, not crash the doctor
        report.devices["torch"] = {"error": f"{type(err).__name__}: {err}"}
        report.failures.append(f"devices: torch failed ({type(err).__name__}: {err})")
    try:
        report.devices["warp"], report.kernel_cache = warp_devices_and_cache()
    except Exception as err:  # likewise for Warp's initialisation
        report.devices["warp"] = {"error": f"{type(err).__name__}: {err}"}
        report.failures.append(f"devices: warp failed to initialise ({type(err).__name__}: {err})")
    root = Path(asset_dir) if asset_dir is not None else default_asset_dir()
    problems = check_assets(root)
    report.assets = {"path": str(root), "files_checked": len(asset_files(root)) if root.is_dir() else 0}
    report.failures += problems
    return report


def format_report(report: DoctorReport) -> str:
    """Human-readable text of a report (without the failure lines, which go to stderr)."""
    lines = ["versions:"]
    width = max(len(k) for k in report.versions)
    lines += [f"  {k:<{width}}  {v if v is not None else 'NOT INSTALLED'}" for k, v in report.versions.items()]
    lines.append("devices:")
    t = report.devices.get("torch", {})
    if "error" in t:
        lines.append(f"  torch: {t['error']}")
    else:
        names = ", ".join(t["cuda_devices"]) or "none"
        lines.append(f"  torch: CUDA {'available' if t['cuda_available'] else 'not available'}; devices: {names}")
    w = report.devices.get("warp", {})
    no_driver = "" if w.get("cuda_driver", True) else " (no CUDA driver found)"
    lines.append(f"  warp:  {w['error']}" if "error" in w else f"  warp:  {', '.join(w['devices'])}{no_driver}")
    if report.kernel_cache:
        kc = report.kernel_cache
        lines.append(f"kernel cache: {kc['path']} ({kc['files']} files, {kc['bytes'] / 2**20:.1f} MiB)")
    lines.append(f"assets: {report.assets.get('path')} ({report.assets.get('files_checked', 0)} files checked)")
    lines.append("all checks passed" if report.ok else f"{len(report.failures)} check(s) failed")
    return "\n".join(lines)
