"""The generated dialect: ``cuas.xml`` (which includes ``common.xml``) as a pymavlink module.

It is generated with pymavlink's mavgen at first use into ``~/.cache/hitl-cuas/mavlink/<hash>/``
(``$HITL_CUAS_CACHE`` overrides the root), keyed by a hash of the XML files and the pymavlink
version: never into git or site-packages.
"""

from __future__ import annotations

import fcntl
import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from types import ModuleType

import numpy as np

XML_PATH = Path(__file__).with_name("cuas.xml")


def cache_root() -> Path:
    return Path(os.environ.get("HITL_CUAS_CACHE") or Path.home() / ".cache" / "hitl-cuas") / "mavlink"


def _source_files() -> list[Path]:
    import pymavlink

    defs = Path(pymavlink.__file__).parent / "dialects" / "v20"
    return [XML_PATH] + [defs / f"{name}.xml" for name in ("common", "standard", "minimal")]


def dialect_hash() -> str:
    import pymavlink

    h = hashlib.sha256()
    h.update(getattr(pymavlink, "__version__", "").encode())
    for path in _source_files():
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _generate(out_dir: Path) -> None:
    from pymavlink.generator import mavgen

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="gen-", dir=out_dir.parent))
    for src in _source_files():
        (tmp / src.name).write_bytes(src.read_bytes())
    opts = mavgen.Opts(str(tmp / "cuas"), wire_protocol="2.0", language="Python3", validate=False)
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        ok = mavgen.mavgen(opts, [str(tmp / "cuas.xml")])
    if ok is False or not (tmp / "cuas.py").exists():
        raise RuntimeError("mavgen failed to generate the cuas dialect")
    try:
        os.replace(tmp, out_dir)
    except OSError:  # another process won the race: use its copy
        pass


_DIALECT: ModuleType | None = None


def dialect() -> ModuleType:
    """The generated pymavlink module for ``cuas.xml`` (generated once, then imported)."""
    global _DIALECT
    if _DIALECT is not None:
        return _DIALECT
    key = dialect_hash()
    out_dir = cache_root() / key
    if not (out_dir / "cuas.py").exists():
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        with open(out_dir.parent / ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not (out_dir / "cuas.py").exists():
                _generate(out_dir)
    name = f"hitl_cuas_mavlink_{key}"
    spec = importlib.util.spec_from_file_location(name, out_dir / "cuas.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    _DIALECT = mod
    return mod


_CRC_EXTRA: np.ndarray | None = None


def crc_extra_table() -> np.ndarray:
    """CRC extra of every message of the dialect by id (-1: not in the dialect)."""
    global _CRC_EXTRA
    if _CRC_EXTRA is None:
        t = np.full(1 << 16, -1, dtype=np.int64)
        for mid, cls in dialect().mavlink_map.items():
            if 0 <= mid < t.shape[0]:
                t[mid] = cls.crc_extra
        _CRC_EXTRA = t
    return _CRC_EXTRA
