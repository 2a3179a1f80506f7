"""``python -m gcs.tlog``: the project's MAVLink dialect for third-party tools.

``python -m gcs.tlog mavlogdump [mavlogdump.py options] LOG``
    runs pymavlink's own ``mavlogdump.py`` (the one beside this Python) on LOG with the ``cuas``
    dialect, so that the project's messages show by name (``CUAS_TRIAL_STATUS {tick : ...}``)
    instead of ``UNKNOWN_54006``. Every option of mavlogdump.py works (``--types``, ``--format``...).
``python -m gcs.tlog dialect-path``
    prints the path of the generated dialect module (``cuas.py``, made by ``codec.dialect()``).

Why a wrapper: pymavlink's ``mavutil`` loads a dialect only as the module
``pymavlink.dialects.v20.<name>`` (v10 with ``--mav10``), inside the installed package, and the
project never generates into site-packages; so the generated module is registered under that
name in this process before mavlogdump.py runs. See ``docs/link.md``, *Reading a tlog*.
"""

from __future__ import annotations

import importlib
import runpy
import shutil
import sys
from pathlib import Path
from types import ModuleType

from gcs.cli import EXIT_BROKEN_PIPE, silence_stdout
from sim_vehicles.protocol import codec

PROG = "python -m gcs.tlog"
DIALECT_NAME = "cuas"
USAGE = (
    f"usage: {PROG} mavlogdump [mavlogdump.py options] LOG   (the tlog, with the project's messages by name)\n"
    f"       {PROG} dialect-path                         (where the generated dialect module is)"
)


def register_dialect(name: str = DIALECT_NAME) -> ModuleType:
    """Make the generated dialect importable as ``pymavlink.dialects.v20.<name>`` (and v10) here.

    ``mavutil.mavlink_connection(..., dialect=name)`` and ``mavutil.set_dialect(name)`` then use it.
    """

    mod = codec.dialect()
    for package_name in ("pymavlink.dialects.v20", "pymavlink.dialects.v10"):
        package = importlib.import_module(package_name)
        sys.modules[f"{package_name}.{name}"] = mod
        setattr(package, name, mod)  # mavutil walks the attributes from ``pymavlink`` down
    return mod


def find_mavlogdump() -> Path | None:
    """pymavlink's ``mavlogdump.py``: beside this Python (a virtualenv's bin/), else on PATH."""
    here = Path(sys.executable).with_name("mavlogdump.py")
    if here.is_file():
        return here
    found = shutil.which("mavlogdump.py")
    return Path(found) if found else None


def _error(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def mavlogdump(args: list[str]) -> int:
    script = find_mavlogdump()
    if script is None:
        return _error("mavlogdump.py not found (it comes with pymavlink: pip install pymavlink)")
    try:
        register_dialect()
    except Exception as exc:  # mavgen failed, or no writable cache: say so in one line
        return _error(f"cannot generate the {DIALECT_NAME} dialect ({exc})")
    if not any(a == "--dialect" or a.startswith("--dialect=") for a in args):
        args = ["--dialect", DIALECT_NAME, *args]
    sys.argv = [str(script), *args]
    try:
        runpy.run_path(str(script), run_name="__main__")
        sys.stdout.flush()
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else _error(str(exc.code)))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        missing = _file_error(exc)  # LOG missing or unreadable (mavutil then tries it as a serial port)
        if missing is None:
            raise
        return _error(f"{missing.filename}: {missing.strerror}")
    return 0


def _file_error(exc: BaseException | None) -> OSError | None:
    """The error of a file that could not be opened, in ``exc`` or the exceptions it came from."""
    while exc is not None:
        if isinstance(exc, OSError) and exc.filename is not None:
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


def main(argv: list[str] | None = None) -> int:
    """Like ``cuas``: bad input is one line and exit 2; a reader closing stdout early, a quiet 141."""
    try:
        code = _main(list(sys.argv[1:] if argv is None else argv))
        sys.stdout.flush()
        return code
    except BrokenPipeError:  # `... | head`: the reader has gone
        silence_stdout()
        return EXIT_BROKEN_PIPE


def _main(argv: list[str]) -> int:
    if not argv:
        return _error("say what to do: mavlogdump [mavlogdump.py options] LOG, or dialect-path (--help)")
    if argv[0] in ("-h", "--help", "help"):
        print(USAGE + "\n\n" + __doc__.strip())
        return 0
    command, rest = argv[0], argv[1:]
    if command == "mavlogdump":
        return mavlogdump(rest)
    if command == "dialect-path":
        if rest:
            return _error(f"dialect-path takes no arguments, got {' '.join(rest)}")

        print(codec.dialect().__file__)
        return 0
    return _error(f"unknown command {command!r} (mavlogdump or dialect-path)")


if __name__ == "__main__":
    sys.exit(main())
