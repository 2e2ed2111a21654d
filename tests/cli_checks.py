"""What the CLI reliability tests check on every case (tests/test_reliability*.py): a command run
in a folder, its one error line, and the folder's files before and after."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from click.testing import CliRunner

from rpc.cli import main

RUNNER = CliRunner()


def run_in(args, cwd: Path, env=None):
    """``rpc ARGS`` run from the folder ``cwd`` (the arguments made strings); click's result."""
    old = os.getcwd()
    os.chdir(cwd)
    try:
        return RUNNER.invoke(main, [str(a) for a in args], env=env)
    finally:
        os.chdir(old)


def error_lines(res) -> list[str]:
    """The lines of the result's stderr that are error lines."""
    return [ln for ln in (res.stderr or "").splitlines() if "error:" in ln]


def assert_one_line(res, code: int, *texts: str) -> str:
    """Exit ``code``, no traceback or stray exception, exactly one error line, holding every one
    of ``texts`` (case aside); returns that line."""
    out = res.output + (res.stderr or "")
    assert res.exit_code == code, out
    assert "Traceback" not in out, out
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    lines = error_lines(res)
    assert len(lines) == 1, out
    for t in texts:
        assert t.lower() in lines[0].lower(), lines[0]
    return lines[0]


def snapshot(folder: Path) -> dict[str, str]:
    """{relative path: SHA-256} of every regular file below ``folder`` (links left out: their
    targets are files of their own)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and not p.is_symlink()}
