"""The `pose2clip` and `grove` command lines: flags derived from the options dataclasses, one
vocabulary, one error policy (exit 2 input, 1 failed job, one line unless --debug), --config files,
and a start without torch."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
import typing
from pathlib import Path

import pytest
import tyro

from grove_rl import cli as grove_cli
from grove_rl.ppo.config import PPOConfig
from pose2clip import cli, demo
from pose2clip.cli_app import Command, run_app
from pose2clip.clip.options import ClipOptions
from pose2clip.model.options import FitOptions
from pose2clip.render.options import RenderError, RenderOptions
from pose2clip.render.views import RenderSpec

ROOT = Path(__file__).resolve().parents[1]
ALL = [*cli.commands(), *grove_cli.COMMANDS]
REQUIRED = {  # the least each command needs on its command line
    "data scan": ["m.toml"], "data build": ["m.toml", "-o", "p.h5"], "render": ["p.h5", "-o", "s"],
    "shards verify": ["s"], "cluster": ["s"], "fit": ["s", "-o", "ck"], "demo": [],
    "train": ["-o", "run"], "play": ["run", "-o", "v.gif"], "envs": [],
}
#: Flags that apply only beside another: the companion is given with them.
COMPANIONS = {"--physics-device": ["--physics", "warp"]}
#: Flags whose unset default (None) has no number to step from, and a valid other value.
OTHER_VALUES = {"--image-size": 96, "--render-size": 96}


def parse(command: Command, argv: list[str], prog: str = "pose2clip") -> tuple[int, object]:
    """Run ``argv`` through the real parser of ``command`` and return (exit status, parsed dataclass)."""
    seen = []
    code = run_app(prog, "test", [dataclasses.replace(command, run=seen.append)], [*command.name.split(), *argv])
    return code, (seen[0] if seen else None)


def by_name(name: str) -> Command:
    return next(c for c in ALL if c.name == name)


def help_text(name: str, capsys) -> str:
    main = grove_cli.main if name in ("train", "play", "envs") else cli.main
    assert main([*name.split(), "--help"]) == 0
    return capsys.readouterr().out


# ---- flags come from the dataclasses --------------------------------------------------------

def _leaves(cls: type, path: tuple[str, ...] = ()):
    """(path, type, flag, metadata) of every non-dataclass field under ``cls``, the flag as tyro names it
    (a field tyro suppresses has no flag: grove train's CLIP seed is the run's --seed)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        inner, *meta = typing.get_args(hint) if typing.get_origin(hint) is typing.Annotated else (hint,)
        if dataclasses.is_dataclass(inner):
            yield from _leaves(inner, path + (f.name,))
            continue
        if tyro.conf.Suppress in meta:
            continue
        names = [m.name for m in meta if getattr(m, "name", None)]
        yield path + (f.name,), inner, "--" + (names[0] if names else f.name).replace("_", "-"), meta


def _other_value(hint, current):
    """A value of type ``hint`` unlike ``current``, and its command-line spelling."""
    union = typing.get_origin(hint) in (typing.Union, type(int | None))
    options = [o for o in (typing.get_args(hint) if union else (hint,)) if o is not type(None)]
    kind = options[0]
    if typing.get_origin(kind) is typing.Literal:
        value = next(v for v in typing.get_args(kind) if v != current)
        return value, [value]
    if typing.get_origin(kind) in (list, tuple):
        value = [7, 9]
        return (tuple(value) if typing.get_origin(kind) is tuple else value), ["7", "9"]
    if kind is bool:
        return (not current), []
    if kind is int:
        value = (current if isinstance(current, int) else 0) + 4  # keeps PPO batches divisible
        return value, [str(value)]
    if kind is float:
        value = (current if isinstance(current, float) else 0.0) + 0.25
        return value, [repr(value)]
    if kind is Path:
        return Path("elsewhere"), ["elsewhere"]
    return "other", ["other"]


def _get(obj, path):
    for name in path:
        obj = getattr(obj, name)
    return obj


@pytest.mark.parametrize("name", list(REQUIRED))
def test_defaults_equal_the_dataclass_defaults_and_every_field_reaches_its_flag(name):
    command = by_name(name)
    code, base = parse(command, REQUIRED[name])
    assert code == 0
    fresh = {f.name: getattr(base, f.name) for f in dataclasses.fields(command.args) if f.default is dataclasses.MISSING
             and f.default_factory is dataclasses.MISSING}
    assert base == command.args(**fresh)  # nothing but the required arguments: every default is the dataclass's
    for path, hint, flag, meta in _leaves(command.args):
        if path[-1] in fresh or any("Positional" in repr(m) for m in meta):
            continue
        current = _get(base, path)
        value, spelled = _other_value(hint, current)
        if flag in OTHER_VALUES:
            value, spelled = OTHER_VALUES[flag], [str(OTHER_VALUES[flag])]
        if hint is bool:
            flag = flag if value else "--no-" + flag[2:]
        code, parsed = parse(command, [*REQUIRED[name], *COMPANIONS.get(flag, []), flag, *spelled])
        assert code == 0, f"{name}: {flag} {spelled}"
        assert _get(parsed, path) == value, f"{name}: {flag} did not reach {'.'.join(path)}"


def test_fit_strategy_and_every_fit_option_reach_fit_options():
    code, parsed = parse(by_name("fit"), ["shards", "-o", "ck", "--strategy", "ddp_spawn", "--devices", "2",
                                          "--hidden", "32", "64", "--no-progress", "-j", "3", "--lr", "0.5"])
    assert code == 0 and isinstance(parsed.options, FitOptions)
    o = parsed.options
    assert (o.strategy, o.devices, o.hidden, o.progress_bar, o.num_workers, o.lr) == ("ddp_spawn", 2, [32, 64], False, 3,
                                                                                      0.5)
    flags = {flag for _, _, flag, _ in _leaves(FitOptions)}
    assert len(flags) == len(dataclasses.fields(FitOptions))  # one flag per field, none dropped
    assert flags >= {"--strategy", "--devices", "--accelerator", "--encoding", "--max-epochs", "--memory-budget-gib"}


def test_nested_render_options_read_well(capsys):
    code, parsed = parse(by_name("render"), ["p.h5", "-o", "s", "--body", "smplx", "--gl", "egl", "--clip-model",
                                             "RN50", "--clip-pretrained", "random", "--seed", "4", "--image-size", "96"])
    assert code == 0
    assert parsed.options.render == RenderSpec(body="smplx", gl_platform="egl", image_size=96)
    assert parsed.options.clip == ClipOptions(model="RN50", pretrained="random", seed=4)
    text = help_text("render", capsys)
    assert "--clip.model" not in text and "--render.body" not in text
    flat = " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())  # the help's words, wrapped lines joined
    assert "(default: laion2b_s34b_b79k)" in flat  # RenderOptions' own defaults
    assert "--image-size {None}|INT image width and height in pixels (None: the CLIP model's input size)" in flat


def test_grove_train_flags_are_ppo_config_fields():
    code, parsed = parse(by_name("train"), ["-o", "run", "--env", "cartpole", "--total-steps", "64", "--lr", "0.01",
                                            "--policy-widths", "8", "8", "--no-progress", "--seed", "5"], prog="grove")
    assert code == 0 and isinstance(parsed.config, PPOConfig)
    assert parsed.config == PPOConfig(env="cartpole", total_steps=64, learning_rate=0.01, policy_widths=(8, 8),
                                      progress_bar=False, seed=5)


# ---- one vocabulary -------------------------------------------------------------------------

VOCABULARY = {  # flag (as a help line spells it) -> the commands that must have it
    r"-o \S+, --out ": ["data build", "render", "cluster", "fit", "demo", "train", "play"],
    r"--no-progress[\s,]": ["data scan", "data build", "render", "fit", "demo", "train"],
    r"--seed INT\b": ["render", "cluster", "fit", "demo", "train", "play"],
    r"-j \S+, --workers ": ["data scan", "data build", "render", "fit", "demo"],
    r"--max-epochs INT\b": ["fit", "demo"],
    r"--threads \S+": ["fit", "demo", "train", "play"],
}


@pytest.mark.parametrize("pattern,names", list(VOCABULARY.items()))
def test_shared_flags_exist_on_every_command_that_needs_them(pattern, names, capsys):
    for name in names:
        assert re.search(pattern, help_text(name, capsys)), f"{name} lacks {pattern}"


def test_no_command_keeps_an_old_spelling(capsys):
    for name in REQUIRED:
        text = help_text(name, capsys)
        for old in ("--output", "--quiet", "-q,", "--no-progress-bar", "--epochs ", "--video", "--memory-gib"):
            assert old not in text, (name, old)


def test_overview_lists_every_command_and_global_flags(capsys):
    assert cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    for command in cli.commands():
        assert f"  {command.name} " in text
    assert "--config FILE" in text and "--debug" in text and "2 usage or input error" in text
    assert cli.main([]) == 2 and "expected a command" in capsys.readouterr().err
    assert cli.main(["data"]) == 2 and "data scan, data build" in capsys.readouterr().err
    assert cli.main(["evaluate"]) == 2 and "unknown command 'evaluate'" in capsys.readouterr().err


# ---- errors: one line, exit 2 for input, 1 for a failed job, --debug for the traceback --------

def _one_line(err: str, prefix: str) -> str:
    assert err.count("\n") == 1 and err.startswith(prefix) and "Traceback" not in err, err
    return err


def test_missing_manifest_is_one_line_and_exit_2_and_debug_shows_the_traceback(tmp_path, capsys):
    absent = tmp_path / "absent.toml"
    assert cli.main(["data", "scan", str(absent), "--no-progress"]) == 2
    err = _one_line(capsys.readouterr().err, "pose2clip data scan: error: ")
    assert str(absent) in err and "expected a manifest TOML file" in err
    assert cli.main(["--debug", "data", "scan", str(absent)]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "PoseDataError" in err


def test_bad_pose_store_or_shard_directory_is_one_line_and_exit_2(tmp_path, capsys):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not an hdf5 file")
    assert cli.main(["render", str(junk), "-o", str(tmp_path / "s"), "--clip-pretrained", "random"]) == 2
    err = _one_line(capsys.readouterr().err, "pose2clip render: error: ")
    assert str(junk) in err and "expected an HDF5 pose store" in err
    assert cli.main(["cluster", str(tmp_path / "no-shards")]) == 2
    assert "expected a shard directory" in _one_line(capsys.readouterr().err, "pose2clip cluster: error: ")


def test_usage_errors_are_one_line_and_exit_2(capsys):
    for argv, words in [(["fit", "s"], "missing required argument: -o PATH, --out PATH"),
                        (["fit", "s", "-o", "c", "--encoding", "nope"], "invalid choice 'nope' for argument '--encoding'"),
                        (["fit", "s", "-o", "c", "--max-epochs", "many"], "--max-epochs"),
                        (["render", "p.h5", "-o", "s", "--bogus"], "Unrecognized options: --bogus"),
                        (["--config"], "--config needs a file name")]:
        assert cli.main(argv) == 2, argv
        err = _one_line(capsys.readouterr().err, "pose2clip")
        assert words in err, (argv, err)
    assert cli.main(["--debug", "fit", "s", "-o", "c", "--encoding", "nope"]) == 2
    assert "Invalid choice" in capsys.readouterr().err  # the parser's full message, its title included


@pytest.mark.parametrize("argv,words", [
    (["render", "p.h5", "-o", "s", "--image-size", "0"], "RenderSpec.image_size: expected a number in [16, 4096], found 0"),
    (["render", "p.h5", "-o", "s", "--clip-batch-size", "0"], "ClipOptions.batch_size: expected a number >= 1, found 0"),
    (["render", "p.h5", "-o", "s", "--clip-batch-size", "-1"], "ClipOptions.batch_size: expected a number >= 1"),
    (["render", "p.h5", "-o", "s", "--limit", "0"], "RenderOptions.limit: expected a number >= 1 or None, found 0"),
    (["render", "p.h5", "-o", "s", "--limit", "-5"], "RenderOptions.limit: expected a number >= 1 or None, found -5"),
    (["render", "p.h5", "-o", "s", "--shard-size", "0"], "RenderOptions.shard_size"),
    (["fit", "s", "-o", "c", "--batch-size", "0"], "FitOptions.batch_size: expected a number >= 1, found 0"),
    (["fit", "s", "-o", "c", "--max-epochs", "0"], "FitOptions.max_epochs: expected a number >= 1, found 0"),
    (["fit", "s", "-o", "c", "--max-epochs", "-1"], "FitOptions.max_epochs"),
    (["fit", "s", "-o", "c", "--eval-poses", "0"], "FitOptions.eval_poses"),
    (["fit", "s", "-o", "c", "--lr", "0"], "FitOptions.lr: expected a positive learning rate"),
    (["fit", "s", "-o", "c", "--warmup-fraction", "1.5"], "FitOptions.warmup_fraction"),
    (["fit", "s", "-o", "c", "--hidden", "16", "0"], "FitOptions.hidden: expected one or more positive widths"),
    (["cluster", "s", "-k", "0"], "ClusterOptions.clusters: expected a number >= 1, found 0"),
])
def test_numeric_flags_out_of_bounds_are_one_line_and_exit_2(argv, words, capsys):
    assert cli.main(argv) == 2, argv
    err = _one_line(capsys.readouterr().err, "pose2clip")
    assert words in err, (argv, err)


def test_fit_refuses_to_replace_an_earlier_fit_unless_asked(tmp_path, capsys):
    from pose2clip.testing.synthetic import write_synthetic_shards

    shards = write_synthetic_shards(tmp_path / "shards", sequences=6, frames=6, dim=8)
    argv = ["fit", str(shards), "-o", str(tmp_path / "ckpt"), "--max-epochs", "1", "-k", "4", "--batch-size", "8",
            "--eval-poses", "4", "--no-progress", "--threads", "1"]
    assert cli.main(argv) == 0
    first = (tmp_path / "ckpt" / "best" / "model.safetensors").read_bytes()
    capsys.readouterr()
    assert cli.main(argv + ["--seed", "1"]) == 2
    err = _one_line(capsys.readouterr().err, "pose2clip fit: error: ")
    assert "holds an earlier fit" in err and "--overwrite" in err
    assert (tmp_path / "ckpt" / "best" / "model.safetensors").read_bytes() == first  # untouched
    assert cli.main(argv + ["--seed", "1", "--overwrite"]) == 0
    assert (tmp_path / "ckpt" / "best" / "model.safetensors").read_bytes() != first


@pytest.mark.parametrize("exc,code,words", [
    (RenderError("render worker process died; the finished shards are intact"), 1, "render worker process died"),
    (RuntimeError("CUDA out of memory"), 1, "CUDA out of memory"),
    (OSError(28, "No space left on device", "/disk/shard.h5"), 1, "/disk/shard.h5: No space left on device"),
    (ZeroDivisionError("division by zero"), 1, "ZeroDivisionError: division by zero (rerun with --debug"),
    (FileNotFoundError(2, "No such file or directory", "x.h5"), 2, "x.h5: No such file or directory"),
    (KeyError("unknown embodiment 'spot'; choose one of ['ant']"), 2, "unknown embodiment 'spot'"),
    (ValueError("shard size must be at least 1,\ngot 0"), 2, "shard size must be at least 1, got 0"),
])
def test_failed_job_exits_1_and_bad_input_2_with_one_line(exc, code, words, capsys):
    @dataclasses.dataclass
    class Args:
        """A command that fails."""

    def run(_):
        raise exc

    assert run_app("pose2clip", "", [Command("job", Args, run)], ["job"]) == code
    assert words in _one_line(capsys.readouterr().err, "pose2clip job: error: ")
    assert run_app("pose2clip", "", [Command("job", Args, run)], ["job", "--debug"]) == code
    assert "Traceback (most recent call last)" in capsys.readouterr().err


def test_interrupt_exits_130(capsys):
    @dataclasses.dataclass
    class Args:
        """Stops."""

    def run(_):
        raise KeyboardInterrupt

    assert run_app("grove", "", [Command("train", Args, run)], ["train"]) == 130
    assert capsys.readouterr().err == "grove train: interrupted\n"


# ---- --config -------------------------------------------------------------------------------

def test_config_file_values_apply_and_flags_override_them(tmp_path):
    config = tmp_path / "run.yaml"
    config.write_text("max_epochs: 7\nhidden: [32, 64]\nprogress: false\nstrategy: ddp\nout: ck\nworkers: 2\n")
    code, parsed = parse(by_name("fit"), ["shards", "--config", str(config), "--max-epochs", "3", "--progress"])
    assert code == 0
    assert parsed.out == Path("ck") and parsed.shard_dir == Path("shards")
    o = parsed.options
    assert (o.max_epochs, o.hidden, o.progress_bar, o.strategy, o.num_workers) == (3, [32, 64], True, "ddp", 2)
    assert o.lr == FitOptions().lr  # untouched fields keep the dataclass default


def test_config_nested_tables_toml_json_and_grove(tmp_path):
    toml = tmp_path / "render.toml"
    toml.write_text('body = "smplx"\ngl = "egl"\nworkers = 0\n[clip]\nmodel = "RN50"\nbatch_size = 8\n')
    code, parsed = parse(by_name("render"), ["p.h5", "-o", "s", "--config", str(toml), "--clip-batch-size", "16"])
    assert code == 0
    assert parsed.options == RenderOptions(render=RenderSpec(body="smplx", gl_platform="egl"),
                                           clip=ClipOptions(model="RN50", batch_size=16), workers=0)
    js = tmp_path / "train.json"
    js.write_text('{"env": "cartpole", "policy_widths": [8, 8], "lr": 0.001, "out": "runs/x", "threads": 2}')
    code, parsed = parse(by_name("train"), [f"--config={js}"], prog="grove")
    assert code == 0 and parsed.out == Path("runs/x") and parsed.threads == 2
    assert parsed.config == PPOConfig(env="cartpole", policy_widths=(8, 8), learning_rate=0.001)


@pytest.mark.parametrize("text,words", [
    ("max_epochs: many\n", "max_epochs: expected int, found 'many'"),
    ("epochs: 3\n", "unknown key 'epochs'; expected one of"),
    ("encoding: nope\n", "encoding: expected one of 'amp15_euler'"),
    ("- 1\n", "expected a mapping of field names to values, found list"),
    ("max_epochs: [\n", "not valid YAML"),
])
def test_bad_config_file_is_exit_2_naming_file_and_key(tmp_path, text, words, capsys):
    config = tmp_path / "run.yaml"
    config.write_text(text)
    assert cli.main(["fit", "s", "-o", "c", "--config", str(config)]) == 2
    err = _one_line(capsys.readouterr().err, "pose2clip fit: error: ")
    assert str(config) in err and words in err
    assert cli.main(["fit", "s", "-o", "c", "--config", str(tmp_path / "none.yaml")]) == 2
    assert "none.yaml: config file not found" in capsys.readouterr().err


@dataclasses.dataclass
class Part:
    x: int = 0


@dataclasses.dataclass
class TwoParts:
    """Two parts."""

    a: Part = dataclasses.field(default_factory=Part)
    b: Part = dataclasses.field(default_factory=Part)


def test_ambiguous_config_key_asks_for_a_path(tmp_path, capsys):
    config = tmp_path / "c.yaml"
    seen = []
    config.write_text("x: 1\n")
    assert run_app("p", "", [Command("two", TwoParts, seen.append)], ["two", "--config", str(config)]) == 2
    assert "key 'x' is ambiguous; write one of a.x, b.x" in capsys.readouterr().err
    config.write_text("b.x: 1\na: {x: 2}\n")
    assert run_app("p", "", [Command("two", TwoParts, seen.append)], ["two", "--config", str(config)]) == 0
    assert seen == [TwoParts(a=Part(2), b=Part(1))]


# ---- fast start, demo manifest --------------------------------------------------------------

def test_building_every_parser_imports_no_heavy_module():
    code = ("import sys, io, contextlib\n"
            "from pose2clip.cli import commands, main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    codes = [main([*c.name.split(), '--help']) for c in commands()] + [main(['--help'])]\n"
            "assert codes == [0] * len(codes), codes\n"
            "heavy = ('torch', 'lightning', 'open_clip', 'mujoco', 'ray', 'pyrender', 'gymnasium')\n"
            "print(sorted(m for m in heavy if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_demo_finds_the_sample_manifest_or_says_how_to_give_one(tmp_path, monkeypatch, capsys):
    assert demo.find_sample_manifest(ROOT / "docs") == ROOT / "datasets" / "manifests" / "sample.toml"
    assert demo.find_sample_manifest(tmp_path) == ROOT / "datasets" / "manifests" / "sample.toml"  # via the checkout
    monkeypatch.setattr(demo, "__file__", str(tmp_path / "site-packages" / "pose2clip" / "demo.py"))  # a wheel
    with pytest.raises(FileNotFoundError, match="not the wheel: run from the checkout or pass --manifest PATH"):
        demo.find_sample_manifest(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["demo", "-o", str(tmp_path / "out")]) == 2
    assert "pass --manifest PATH" in _one_line(capsys.readouterr().err, "pose2clip demo: error: ")
