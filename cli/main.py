"""Entry point of the `luojia` console script.

Imports every command module, runs the Typer app and turns library errors into one-line
messages and exit codes (2 bad input, 3 no solution, 130 interrupted), never a traceback.
"""

from __future__ import annotations

import errno
import importlib
import os
import pkgutil
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rich.console import Console

# Only the standard library is imported at module level: typer, rich, numpy and the commands
# load inside run()'s handlers, so a Ctrl-C during start-up exits 130, not with a traceback.
INTERRUPTED_EXIT = 130
#: Click's usage errors (a bad option value, a missing argument) are bad input, as ours are.
USAGE_EXIT = 2


def _register_commands() -> None:
    from luojia_cli import commands

    for mod in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        importlib.import_module(f"{commands.__name__}.{mod.name}")


def run(argv: list[str] | None = None) -> int:
    """Run the CLI on ``argv`` (default: sys.argv) and return the exit code."""
    try:
        return _run(argv)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return INTERRUPTED_EXIT


def _run(argv: list[str] | None) -> int:
    from rich.markup import escape

    from luojia_cli.app import app
    from luojia_cli.common import err_console, remember_invocation, sigterm_as_interrupt
    from luojia_map.errors import Interrupted, LuojiaError

    remember_invocation(list(sys.argv[1:] if argv is None else argv))
    _register_commands()
    code = 0
    try:
        with sigterm_as_interrupt():
            result = app(args=argv, prog_name="luojia", standalone_mode=False)
        code = result if isinstance(result, int) else 0
        if code == INTERRUPTED_EXIT:  # typer turned a Ctrl-C into a bare exit code
            err_console.print("interrupted", highlight=False)
    except LuojiaError as exc:
        err_console.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False, soft_wrap=True)
        code = exc.exit_code
    except KeyboardInterrupt:
        err_console.print("interrupted", highlight=False)
        code = Interrupted.exit_code
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except OSError as exc:
        if exc.errno not in _USER_PATH_ERRORS:
            code = _click_exit_code(exc, err_console)
        else:  # the user's path or disk (a name too long, no permission, disk full): exit 2
            where = f"{exc.filename}: " if exc.filename is not None else ""
            err_console.print(
                f"[red]error:[/red] {escape(where + (exc.strerror or str(exc)))}",
                highlight=False,
                soft_wrap=True,
            )
            code = USAGE_EXIT
    except Exception as exc:
        code = _click_exit_code(exc, err_console)
    return code


#: OSErrors that come from the paths given or the machine's disk, not from a bug in luojia
_USER_PATH_ERRORS = frozenset(
    {
        errno.ENAMETOOLONG,
        errno.ENOENT,
        errno.ENOTDIR,
        errno.EISDIR,
        errno.EACCES,
        errno.EPERM,
        errno.EROFS,
        errno.ENOSPC,
        errno.EDQUOT,
        errno.ELOOP,
        errno.EEXIST,
    }
)


def _click_exit_code(exc: Exception, err_console: Console) -> int:
    """Exit code for Click's own exceptions (usage errors, Exit, Abort); others are bugs.

    Typer vendors Click, so the classes are matched by shape rather than imported.
    """
    from rich.markup import escape

    exit_code = getattr(exc, "exit_code", None)
    name = type(exc).__name__
    if name == "Exit" and isinstance(exit_code, int):
        if isinstance(exc.__cause__, KeyboardInterrupt):  # typer's own Ctrl-C handling
            err_console.print("interrupted", highlight=False)
        return exit_code
    if name == "Abort":
        err_console.print("aborted", highlight=False)
        return INTERRUPTED_EXIT
    if hasattr(exc, "format_message") and isinstance(exit_code, int):
        err_console.print(
            f"[red]error:[/red] {usage_line(exc)}", highlight=False, soft_wrap=True, markup=True
        )
        return USAGE_EXIT
    if os.environ.get("LUOJIA_DEBUG"):
        raise exc
    err_console.print(
        f"[red]internal error:[/red] {type(exc).__name__}: {escape(str(exc))} "
        "(a bug in luojia; rerun with LUOJIA_DEBUG=1 for the traceback)",
        highlight=False,
        soft_wrap=True,
    )
    return 1


def usage_line(exc: Exception) -> str:
    """One line for a Click usage error: its message and where to read the help.

    Click prints three lines (usage, "Try ... --help", the error); the usage line is the
    help's first line anyway, so one line says it all. Typer's validation prefixes some
    messages with "Value error, ", which says nothing to a user.
    """
    from rich.markup import escape

    message = getattr(exc, "format_message", None)
    text = " ".join(str(message() if callable(message) else exc).split())
    text = text.replace("Value error, ", "")
    ctx = getattr(exc, "ctx", None)
    path = getattr(ctx, "command_path", None) or "luojia"
    return escape(f"{text} (see '{path} -h')")


def main() -> None:
    """Console-script entry: run and exit with the code.

    Once the exit code is known, a late Ctrl-C (pressed while the interpreter shuts down)
    is held back, so it cannot turn a finished run into a death by signal.
    """
    code = run()
    import signal

    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    sys.exit(code)


if __name__ == "__main__":
    main()
