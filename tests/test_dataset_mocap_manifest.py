"""Manifests over a user's mocap files: unknown options, overlapping globs, the import report, no leftovers."""

from pathlib import Path

import pytest

import mocap_rigs as rigs
from pose2clip import cli
from pose2clip.dataset.build import build_pose_store, plan_files
from pose2clip.dataset.manifest import load_manifest
from pose2clip.formats.errors import PoseDataError

ROOT, LOCAL = rigs.walking_motion(8)
MANIFEST = """
schema = "pose2clip.manifest/1"
name = "mine"
root = "data"
[split]
val_fraction = 0.5
[sources.walks]
kind = "bvh"
files = ["walks/*.bvh"]
"""


def make(tmp_path: Path, extra: str = "", files: dict[str, str] | None = None) -> Path:
    for name, text in (files or {"walks/a.bvh": rigs.rig_text(ROOT, LOCAL)}).items():
        (tmp_path / "data" / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "data" / name).write_text(text)
    path = tmp_path / "m.toml"
    path.write_text(MANIFEST + extra)
    return path


def test_an_unknown_loader_option_names_the_key_and_the_allowed_ones(tmp_path, capsys):
    path = make(tmp_path, 'options = { jointmap = "mine.toml" }\n')
    with pytest.raises(PoseDataError) as info:
        load_manifest(path)
    assert info.value.field == "sources.walks.options.jointmap"
    assert "'joint_map'" in info.value.expected and "'keep_implausible'" in info.value.expected
    assert cli.main(["data", "scan", str(path), "--no-progress"]) == 2
    assert "sources.walks.options.jointmap" in capsys.readouterr().err
    with pytest.raises(PoseDataError, match="skeleton"):  # a BVH loader takes no skeleton file
        load_manifest(make(tmp_path, 'paths = { skeleton = "x.asf" }\n'))


def test_two_sources_matching_one_file_is_an_error_naming_both(tmp_path, capsys):
    path = make(tmp_path, '[sources.all]\nkind = "bvh"\nfiles = ["**/*.bvh"]\n')
    with pytest.raises(PoseDataError, match="sources.walks") as info:
        plan_files(load_manifest(path), tmp_path / "data")
    assert info.value.field == "sources.all.files" and "walks/a.bvh" in info.value.found
    assert cli.main(["data", "build", str(path), "-o", str(tmp_path / "p.h5"), "--no-progress"]) == 2
    assert not (tmp_path / "p.h5.parts").exists()


def test_a_build_that_loads_nothing_leaves_no_parts_folder(tmp_path):
    path = make(tmp_path, files={"walks/bad.bvh": "HIERARCHY\nROOT Hips\n{\n"})
    report = build_pose_store(path, None, tmp_path / "p.h5", workers=1)
    assert not report["written"] and report["bad_files"]
    assert not (tmp_path / "p.h5.parts").exists()


def test_the_build_report_says_what_was_recognised_and_counts_kept_implausible_files(tmp_path, capsys):
    flip = {"left": "right", "right": "left"}
    swapped = ["name = 'swapped'", "format = 'bvh'", "[joints]"] + [
        f"{flip.get(k.split('_')[0], k.split('_')[0])}_{k.split('_', 1)[1]} = '{v}'" if "_" in k else f"{k} = '{v}'"
        for k, v in rigs.SMPL_OF.items()]
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "swapped.toml").write_text("\n".join(swapped) + "\n")
    extra = ('[sources.odd]\nkind = "bvh"\nfiles = ["odd/*.bvh"]\noptions = { keep_implausible = true }\n'
             'paths = { joint_map = "swapped.toml" }\n')
    files = {"walks/a.bvh": rigs.rig_text(ROOT, LOCAL),
             "walks/z.bvh": rigs.rig_text(ROOT, LOCAL, world=rigs.Y_UP_TO_Z_UP),
             "odd/b.bvh": rigs.rig_text(ROOT, LOCAL)}
    path = make(tmp_path, extra, files)
    report = build_pose_store(path, None, tmp_path / "p.h5", workers=1)
    assert report["written"]
    imports = {i["file"]: i["import"] for i in report["imports"]}
    assert imports["walks/a.bvh"]["joint_map"] == "mixamo" and imports["walks/a.bvh"]["up"] == "y"
    assert imports["walks/z.bvh"]["up"] == "z" and imports["walks/z.bvh"]["up_from"] == "detected"
    assert imports["walks/a.bvh"]["plausibility"]["left_right"] == {"hips": "ok", "shoulders": "ok"}
    assert report["sources"]["odd"]["implausible_kept"] == 1 and report["sources"]["walks"]["implausible_kept"] == 0
    [kept] = report["implausible_kept_files"]
    assert kept["file"] == "odd/b.bvh" and any("swapped" in p for p in kept["problems"])
    assert report["files_from_resume_cache"] == 0
    assert cli.main(["data", "build", str(path), "-o", str(tmp_path / "q.h5"), "--no-progress", "-j", "1"]) == 0
    assert "kept although implausible (source odd, keep_implausible): odd/b.bvh" in capsys.readouterr().out
