"""The lock files (locks/*.txt) and their drift check (tools/locks.py)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]
MAIN_LOCK, REALISM_LOCK = ROOT / "locks" / "main.txt", ROOT / "locks" / "realism.txt"
sys.path.insert(0, str(ROOT / "tools"))
import locks  # noqa: E402


def _check(*args: str, pythonpath: Path | None = None) -> subprocess.CompletedProcess:
    env = None if pythonpath is None else {"PYTHONPATH": str(pythonpath), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, str(ROOT / "tools" / "locks.py"), "check", *args],
                          capture_output=True, text=True, env=env, timeout=120)


def _lock_of_this_venv(path: Path) -> Path:
    """A lock that pins what this interpreter has now, so that each test sees only the drift it makes."""
    path.write_text("".join(f"{name}=={version} \\\n    --hash=sha256:00\n"
                            for name, version in sorted(locks.installed_versions().items())
                            if name not in locks.UNLOCKED))
    return path


def _fake_distribution(site: Path, name: str, version: str) -> None:
    """A distribution's metadata as pip leaves it, on a path entry that comes before site-packages."""
    info = site / f"{name}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")


def test_the_locks_pin_every_package_exactly_with_hashes():
    main, realism = locks.read_pins(MAIN_LOCK), locks.read_pins(REALISM_LOCK)
    assert main["torch"] == "2.14.1" and main["torchvision"] == "0.29.1"
    assert main["mujoco"] == main["mujoco-warp"] == main["mujoco-core"] == "4.2.0"
    assert realism["mediapipe"] == "0.10.14" and realism["protobuf"].startswith("4.")
    assert main["setuptools"] and main["wheel"] and main["pytest-xdist"]  # the build back-end and the runner
    for lock in (MAIN_LOCK, REALISM_LOCK):
        blocks = lock.read_text().split("\n")
        for number, line in enumerate(blocks):
            if locks._PIN.match(line):
                assert line.endswith("\\") and "--hash=sha256:" in blocks[number + 1], f"{lock.name}: {line}"
    shared = (main.keys() & realism.keys()) - {"protobuf"}
    assert shared and all(main[name] == realism[name] for name in shared)  # one version of each in the layer


def test_the_pyproject_ranges_admit_the_locked_versions():
    """The ranges that `pip install pose2clip` resolves against say what the lock was built from."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    main, realism = locks.read_pins(MAIN_LOCK), locks.read_pins(REALISM_LOCK)
    extras = project["optional-dependencies"]
    for pins, requirements in ((main, project["dependencies"] + extras["test"] + extras["warp"]),
                               (realism, extras["realism"])):
        for text in requirements:
            requirement = Requirement(text)
            version = pins[locks.normalise(requirement.name)]
            assert requirement.specifier.contains(version), f"{text} does not admit the locked {version}"


def test_a_version_changed_by_hand_is_one_line_naming_it(tmp_path):
    lock = _lock_of_this_venv(tmp_path / "lock.txt")
    _fake_distribution(tmp_path / "site", "numpy", "1.0.0")  # found before the venv's numpy, as a by-hand install is
    result = _check(str(lock), pythonpath=tmp_path / "site")
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert lines == [f"lock drift: numpy 1.0.0 is installed but {lock} pins numpy=={locks.read_pins(lock)['numpy']}"
                     f"; reinstall from the lock: make clean venv"]


def test_a_package_outside_the_lock_and_a_missing_one_are_named(tmp_path):
    _fake_distribution(tmp_path / "site", "zz-extra", "0.1")
    lock = _lock_of_this_venv(tmp_path / "lock.txt")
    lock.write_text(lock.read_text() + "aa-missing==1.0 \\\n    --hash=sha256:00\n")
    result = _check(str(lock), pythonpath=tmp_path / "site")
    assert result.returncode == 1
    assert result.stderr.strip() == (f"lock drift: aa-missing is locked at 1.0 in {lock} but not installed (and 1 more)"
                                     "; reinstall from the lock: make clean venv")
    assert locks.drift({"a": "1"}, {"a": "1", "zz-extra": "0.1", "pip": "9"}, "L") == ["zz-extra 0.1 is installed but not in L"]


def test_a_later_lock_overrides_an_earlier_one_as_a_layer_does(tmp_path):
    base = _lock_of_this_venv(tmp_path / "base.txt")
    _fake_distribution(tmp_path / "site", "numpy", "1.0.0")
    layer = tmp_path / "layer.txt"
    layer.write_text("numpy==1.0.0 \\\n    --hash=sha256:00\n")
    result = _check(str(base), str(layer), pythonpath=tmp_path / "site")
    # the layer's pin is the one that counts, so the versions agree; pip check then sees numpy 1.0 under scipy
    assert result.returncode == 1 and result.stderr.startswith("pip check: ") and "numpy" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_bad_lock_files_are_named(tmp_path):
    empty, twice = tmp_path / "empty.txt", tmp_path / "twice.txt"
    empty.write_text("# nothing\n")
    twice.write_text("Foo_Bar==1\nfoo-bar==2\n")
    with pytest.raises(ValueError, match="empty.txt: no 'name==version' pins"):
        locks.read_pins(empty)
    with pytest.raises(ValueError, match="twice.txt:2: foo-bar is pinned twice"):
        locks.read_pins(twice)


@pytest.mark.skipif(Path(sys.prefix).resolve() != (ROOT / ".venv").resolve(), reason="runs in the project's .venv only")
def test_the_project_venv_equals_the_lock():
    result = _check(str(MAIN_LOCK))
    assert result.returncode == 0, result.stderr
