"""The lock files under ``locks/``: read their pins, and check an environment against them.

    python tools/locks.py check locks/main.txt          # exit 1 with one line at the first drift
    python tools/locks.py check locks/main.txt locks/realism.txt --tolerate tensorboard   # a layer
    python tools/locks.py pins locks/main.txt --except protobuf   # name==version lines (constraints)

``check`` compares every distribution the running interpreter sees (the first of each name on
``sys.path``, as ``import`` would find it) with the locks' exact pins (a later lock's pin overrides
an earlier one's, as a layer's packages shadow its base's), then runs ``pip check``, leaving out
the complaints about the ``--tolerate`` packages. It prints a single line naming the first package
that differs (and how many more do), so a venv that drifted from the lock fails before any test
does. The project itself and the installer (pip) are not locked.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

#: Installed but never in a lock: the project (installed from the work tree) and the installer.
UNLOCKED = frozenset({"pose2clip", "pip"})
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def normalise(name: str) -> str:
    """A distribution name as PEP 503 compares them (``Foo_Bar`` == ``foo-bar``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_pins(lock: Path) -> dict[str, str]:
    """The lock's ``name==version`` pins by normalised name (hashes, comments and markers skipped)."""
    pins: dict[str, str] = {}
    for number, line in enumerate(lock.read_text(encoding="utf-8").splitlines(), 1):
        match = _PIN.match(line)
        if match:
            name = normalise(match.group(1))
            if name in pins:
                raise ValueError(f"{lock}:{number}: {name} is pinned twice")
            pins[name] = match.group(2)
    if not pins:
        raise ValueError(f"{lock}: no 'name==version' pins found")
    return pins


def installed_versions() -> dict[str, str]:
    """The version of each distribution this interpreter imports: the first of a name on ``sys.path``."""
    versions: dict[str, str] = {}
    for dist in importlib.metadata.distributions():
        name = dist.metadata["Name"]
        if name:
            versions.setdefault(normalise(name), dist.version)
    return versions


def drift(pins: dict[str, str], installed: dict[str, str], lock: str) -> list[str]:
    """One sentence per difference between the pins of ``lock`` and what is installed, in name order."""
    problems = []
    for name in sorted(pins.keys() | installed.keys()):
        want, have = pins.get(name), installed.get(name)
        if name in UNLOCKED or want == have:
            continue
        if have is None:
            problems.append(f"{name} is locked at {want} in {lock} but not installed")
        elif want is None:
            problems.append(f"{name} {have} is installed but not in {lock}")
        else:
            problems.append(f"{name} {have} is installed but {lock} pins {name}=={want}")
    return problems


def pip_check_failures(tolerated: set[str]) -> list[str]:
    """``pip check``'s complaints (one line each), less those about a tolerated package."""
    result = subprocess.run([sys.executable, "-m", "pip", "check"], capture_output=True, text=True)
    if result.returncode == 0:
        return []
    lines = [line for line in (result.stdout + result.stderr).splitlines() if line.strip()]
    return [line for line in lines if normalise(line.split()[0]) not in tolerated]


def check(locks: list[Path], tolerated: set[str]) -> int:
    """Print one line and return 1 at the first drift or ``pip check`` failure; 0 when all agree."""
    pins: dict[str, str] = {}
    for lock in locks:
        pins.update(read_pins(lock))
    named = " + ".join(map(str, locks))
    problems = drift(pins, installed_versions(), named)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        print(f"lock drift: {problems[0]}{more}; reinstall from the lock: make clean venv", file=sys.stderr)
        return 1
    failures = pip_check_failures(tolerated)
    if failures:
        more = f" (and {len(failures) - 1} more)" if len(failures) > 1 else ""
        print(f"pip check: {failures[0]}{more}", file=sys.stderr)
        return 1
    print(f"{sys.prefix}: {len(pins)} packages as {named} pins them; pip check passed")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    check_parser = commands.add_parser("check", help="this interpreter's packages against the LOCKs, then pip check")
    check_parser.add_argument("locks", type=Path, nargs="+", metavar="LOCK")
    check_parser.add_argument("--tolerate", nargs="*", default=[], metavar="NAME",
                              help="packages whose pip check complaints are expected (a layer's shadowed base)")
    pins_parser = commands.add_parser("pins", help="print LOCK's pins as name==version lines")
    pins_parser.add_argument("lock", type=Path)
    pins_parser.add_argument("--except", dest="excluded", nargs="*", default=[], metavar="NAME")
    args = parser.parse_args(argv)
    if args.command == "check":
        return check(args.locks, {normalise(name) for name in args.tolerate})
    excluded = {normalise(name) for name in args.excluded}
    for name, version in read_pins(args.lock).items():
        if name not in excluded:
            print(f"{name}=={version}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
