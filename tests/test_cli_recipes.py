"""``segarm train RECIPE``: one parser per recipe, generated from its config dataclass; ``segarm models``."""

import argparse
import dataclasses
import json
import os
import re
import shlex
import subprocess
import sys
import types
import typing
from pathlib import Path

import pytest

from agents.cli import build_parser, main
from agents.cli.options import add_options, flag, option
from agents.cli.recipes import BY_NAME, RECIPES, GoalSetter, IKStepDQN, IKStepFinetune, Local, config

ROOT = Path(__file__).resolve().parents[1]
NAMES = {"local", "goal-setter", "goal-setter-dqn", "goal-setter-apg", "ik-step-dqn", "ik-step-finetune",
         "local-finetune", "flat", "mappo", "ippo", "ddpg", "td3"}
ALIASES = {"subgoals": GoalSetter, "coordinator": IKStepDQN, "hierarchical": IKStepFinetune}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action, = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def _recipe_parsers() -> dict[str, argparse.ArgumentParser]:
    return _subparsers(_subparsers(build_parser())["train"])


def _options(recipe) -> set[str]:
    return {flag(f.name) for f in dataclasses.fields(recipe)}


def _help(capsys, *argv) -> set[str]:
    """The options ``segarm ARGV --help`` lists (its option lines, not the options its texts mention)."""
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    return set(re.findall(r"^  (--[a-z-]+)", capsys.readouterr().out, re.MULTILINE))


def test_the_recipes_and_their_aliases():
    assert {r.what for r in RECIPES} == NAMES and len(RECIPES) == len(NAMES)
    parsers = _recipe_parsers()
    assert set(parsers) == NAMES | set(ALIASES)
    for alias, recipe in ALIASES.items():
        assert parsers[alias] is parsers[recipe.what] and BY_NAME[alias] is recipe
        cfg = config(build_parser().parse_args(["train", alias, "--seed", "3"]))
        assert type(cfg) is recipe and cfg.what == recipe.what and cfg.seed == 3
    from agents.cli.train import RUN

    assert set(RUN) == NAMES  # (every recipe trains)


@pytest.mark.parametrize("recipe", RECIPES, ids=lambda r: r.what)
def test_each_recipe_parser_is_its_dataclass(recipe):
    """Generated: one option per field, named after it, with its default, help, choices and nargs; nothing else."""
    parser = _recipe_parsers()[recipe.what]
    actions = {a.dest: a for a in parser._actions if not isinstance(a, argparse._HelpAction)}
    fields = {f.name: f for f in dataclasses.fields(recipe)}
    assert list(actions) == list(fields)
    hints = typing.get_type_hints(recipe)
    for name, f in fields.items():
        action = actions[name]
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        assert action.option_strings == [flag(name)] and action.default == default
        assert f.metadata["help"] and action.help.startswith(f.metadata["help"])
        hint = hints[name]
        if hint is bool:
            assert isinstance(action, argparse._StoreTrueAction)
            continue
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            hint, = (a for a in typing.get_args(hint) if a is not type(None))
        assert (action.nargs == "+") == (typing.get_origin(hint) is list)
        if typing.get_origin(hint) is list:
            hint, = typing.get_args(hint)
        if typing.get_origin(hint) is typing.Literal:
            assert tuple(action.choices) == typing.get_args(hint)
            hint = type(action.choices[0])
        else:
            assert action.choices is None
        assert action.type is f.metadata.get("type", hint)
    defaults = config(build_parser().parse_args(["train", recipe.what]))
    assert defaults == recipe()  # (no option given: the dataclass's defaults)


@pytest.mark.parametrize("recipe", RECIPES, ids=lambda r: r.what)
def test_each_recipe_help_lists_its_own_options(capsys, recipe):
    assert _help(capsys, "train", recipe.what) == _options(recipe)
    for alias in recipe.aliases:
        assert _help(capsys, "train", alias) == _options(recipe)


def test_the_options_are_the_recipes_own(capsys):
    local, goal_setter = _help(capsys, "train", "local"), _help(capsys, "train", "goal-setter")
    assert "--algo" not in local and {"--env", "--ppo", "--hold-subgoals", "--distribution"} <= local
    assert {"--algo", "--start", "--sizes", "--mix", "--local"} <= goal_setter and "--env" not in goal_setter
    mappo = _help(capsys, "train", "mappo")
    assert mappo == {"--num-segments", "--seed", "--log-dir", "--threads", "--ship", "--num-envs",
                     "--iterations", "--resume", "--device"}
    assert "--coordinator" in _help(capsys, "train", "ik-step-finetune")
    assert "--coordinator" not in _help(capsys, "train", "ik-step-dqn")
    before = {  # (the options of the one namespace that served every recipe before)
        "--algo", "--start", "--save-every", "--sizes", "--mix", "--teacher-rounds", "--learning-rate",
        "--final-learning-rate", "--updates", "--teacher-influence", "--blind-teacher", "--near-weight",
        "--clearance-weight", "--barrier-weight", "--horizon", "--clearance-within", "--num-envs", "--num-segments",
        "--iterations", "--coordinator", "--env-steps", "--local", "--agnostic", "--eps-schedule", "--subgoal-frame",
        "--demonstrations", "--finetune-segments", "--seed", "--log-dir", "--resume", "--device", "--threads",
        "--env", "--ppo", "--hold-subgoals", "--replay-hard", "--hold-top", "--demo-loss", "--demo-decay",
        "--distribution", "--ship"}
    new = {"--her", "--eps-start", "--eval-arms", "--n-step"}  # (goal-setter-dqn's own: the DQN from reward alone)
    goal_td3 = {"--reward", "--her-goals", "--curiosity", "--episode-length"}  # (td3 / ddpg: HER, demos, curiosity)
    assert set().union(*(_options(r) for r in RECIPES)) == before | new | goal_td3 | {"--exploration",
                                                                                    "--critic-warmup"}
    assert goal_td3 | {"--her", "--demonstrations", "--updates"} <= _help(capsys, "train", "td3")
    assert "--critic-warmup" in _help(capsys, "train", "local-finetune")  # (phase 2b from reward: its own)
    assert new <= _help(capsys, "train", "goal-setter-dqn") and not new & goal_setter
    assert "--exploration" in _help(capsys, "train", "td3") and "--exploration" in _help(capsys, "train", "ddpg")


@pytest.mark.parametrize("recipe", RECIPES, ids=lambda r: r.what)
def test_an_option_of_another_recipe_is_an_error_naming_it(capsys, recipe):
    foreign = sorted(set().union(*(_options(r) for r in RECIPES)) - _options(recipe))
    assert foreign
    for option_ in foreign:
        with pytest.raises(SystemExit) as exc:  # (the parser: nothing trains)
            build_parser().parse_args(["train", recipe.what, option_, "1"])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert f"segarm train {recipe.what}: error: unrecognized arguments: {option_}" in err
        takers = ", ".join(r.what for r in RECIPES if option_ in _options(r))
        assert f"{option_} is an option of {takers}, not of {recipe.what}" in err


def test_unknown_options_and_bad_values(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["train", "local", "--warp-speed", "9"])
    assert exc.value.code == 2 and "unrecognized arguments: --warp-speed 9" in capsys.readouterr().err
    for argv, message in ((["flat", "--algo", "td3"], "argument --algo: invalid choice: 'td3'"),
                          (["goal-setter", "--mix", "space"], "argument --mix: invalid choice: 'space'"),
                          (["goal-setter", "--sizes", "0"], "argument --sizes: expected an integer >= 1"),
                          (["mappo", "--iterations", "-1"], "argument --iterations: expected an integer >= 0"),
                          (["local", "--env", "hold_penalty"], "argument --env: expected KEY=VALUE")):
        with pytest.raises(SystemExit) as exc:
            build_parser().parse_args(["train", *argv])
        assert exc.value.code == 2 and message in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["train"])
    assert exc.value.code == 2 and "RECIPE" in capsys.readouterr().err


def test_config_holds_the_parsed_values():
    cfg = config(build_parser().parse_args(["train", "local", "--num-envs", "8", "--env", "hold_penalty=2",
                                            "subgoal_frame=base", "--hold-top", "--distribution", "beta"]))
    assert cfg == Local(num_envs=8, env=[("hold_penalty", 2), ("subgoal_frame", "base")], hold_top=True,
                        distribution="beta")
    cfg = config(build_parser().parse_args(["train", "subgoals", "--sizes", "2", "4", "--mix", "free", "--algo",
                                            "apg", "--clearance-within", "0.05"]))
    assert cfg == GoalSetter(sizes=[2, 4], mix=["free"], algo="apg", clearance_within=0.05)
    assert GoalSetter().mix == GoalSetter().mix and GoalSetter().mix is not GoalSetter().mix  # (a list each)
    cfg = config(build_parser().parse_args(["train", "hierarchical", "--finetune-segments", "2", "3"]))
    assert cfg == IKStepFinetune(finetune_segments=[2, 3]) and cfg.num_envs is None


def test_add_options_from_any_dataclass():
    @dataclasses.dataclass
    class Toy:
        count: int = option(3, "how many")
        name: str | None = option(None, "a name", metavar="NAME")
        on: bool = option(False, "a flag")
        sizes: list[int] = option([1, 2], "sizes")
        mode: typing.Literal["a", "b"] = option("a", "the mode (default a)")

    parser = argparse.ArgumentParser()
    add_options(parser, Toy)
    assert vars(parser.parse_args([])) == dataclasses.asdict(Toy())
    assert Toy(**vars(parser.parse_args(["--count", "5", "--name", "x", "--on", "--sizes", "3", "--mode", "b"]))) \
        == Toy(5, "x", True, [3], "b")
    text = parser.format_help()
    assert "how many (default 3)" in text and "sizes (default 1 2)" in text and "(default a) (default" not in text
    assert "--name NAME" in text

    @dataclasses.dataclass
    class On:
        on: bool = option(True, "a flag that could not be turned off")

    with pytest.raises(TypeError, match="False"):
        add_options(argparse.ArgumentParser(), On)


def test_help_imports_no_recipe():
    """``segarm --help`` and ``segarm train [RECIPE] --help`` import none of the training code beyond what ``import
    agents`` does (and no torch where it does not)."""
    code = """
import sys
import agents
torch_already, before = "torch" in sys.modules, set(sys.modules)
from agents.cli import main
for argv in (["--help"], ["train", "--help"], ["train", "local", "--help"], ["train", "subgoals", "--help"]):
    try:
        main(argv)
    except SystemExit as exc:
        assert exc.code == 0, argv
heavy = sorted(m for m in set(sys.modules) - before if m.startswith(("agents.train", "agents.cli.train", "rsl_rl",
                                                                     "torch")))
assert not heavy, heavy
assert torch_already or "torch" not in sys.modules
"""
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, capture_output=True, timeout=120,
                   env={**os.environ, "PYTHONPATH": str(ROOT)})


def test_models(capsys):
    registry = pytest.importorskip("agents.registry")
    assert main(["models"]) == 0
    assert capsys.readouterr().out == registry.table() + "\n"
    assert main(["models", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(registry.records(), default=str))
    with pytest.raises(SystemExit) as exc:
        main(["models", "--algo", "dqn"])
    assert exc.value.code == 2


def test_models_prints_the_registry_table_or_its_records(monkeypatch, capsys):
    """``segarm models`` is agents.registry's table, ``--json`` its records (here a stand-in registry)."""
    import agents

    stub = types.ModuleType("agents.registry")
    stub.table = lambda: "name | kind\nlocal | local"
    stub.records = lambda: [{"name": "local", "kind": "local", "path": Path("agents/shipped/x.pt")}]
    monkeypatch.setitem(sys.modules, "agents.registry", stub)
    monkeypatch.setattr(agents, "registry", stub, raising=False)
    assert main(["models"]) == 0 and capsys.readouterr().out == "name | kind\nlocal | local\n"
    assert main(["models", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == [{"name": "local", "kind": "local", "path": "agents/shipped/x.pt"}]


def test_torchrun_takes_the_rsl_rl_recipes_configs(monkeypatch):
    """Under torchrun a recipe's config gets its rank's device, seed and log dir; the recipes that are not rsl-rl
    PPO (and have no --device) are refused."""
    from agents.cli.train import distributed

    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("LOCAL_RANK", "1")
    cfg = config(build_parser().parse_args(["train", "coordinator", "--algo", "ppo", "--device", "cuda", "--seed",
                                            "5"]))
    assert distributed(cfg) == 1 and (cfg.device, cfg.seed, cfg.log_dir) == ("cuda:1", 6, "runs/ik-step-dqn_rank1")
    for argv in (["coordinator"], ["subgoals"], ["hierarchical"], ["flat", "--algo", "dqn"]):
        with pytest.raises(ValueError, match="rsl-rl PPO recipes"):
            distributed(config(build_parser().parse_args(["train", *argv])))


def _commands(text: str) -> list[list[str]]:
    """The ``segarm`` command lines in a shell snippet (``A='...'; segarm train ... $A ...; ...``), as argv."""
    lexer = shlex.shlex(text, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    statements, current, names = [], [], {}
    for token in [*lexer, ";"]:
        if token not in (";", "&&"):
            current.append(token)
            continue
        if len(current) == 1 and re.fullmatch(r"[A-Za-z_]\w*=.*", current[0]):
            name, _, value = current[0].partition("=")
            names[name] = shlex.split(value)
        elif current and current[0] == "segarm":
            argv = current[1:current.index("(")] if "(" in current else current[1:]
            statements.append([a for token in argv for a in (names[token[1:]] if token.startswith("$") else [token])])
        current = []
    return statements


def test_the_registry_commands_parse():
    """Every ``segarm`` command a shipped model's record gives to remake it is one this parser takes."""
    registry = pytest.importorskip("agents.registry")
    commands = [argv for record in registry.records() for argv in _commands(record.get("command") or "")]
    assert commands and any(argv[0] == "train" for argv in commands)
    for argv in commands:
        build_parser().parse_args(argv)  # (an error: SystemExit 2)
    assert _commands("L='--local x.pt'; segarm train subgoals $L --seed 1 && segarm demo (note)") == [
        ["train", "subgoals", "--local", "x.pt", "--seed", "1"], ["demo"]]
