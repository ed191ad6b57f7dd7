"""The documentation does not go stale: its generated pages cover the registries, its snippets run, its command
lines name real scripts and flags, and the README stays a short front page of the site.

* Every registered env id, robot and controller has its generated page (``docs/_scripts/gen_pages.py`` writes them
  into a temporary folder here, as the Sphinx build does into ``docs/``).
* Every ```` ```python ```` block of ``docs/`` (the guides, getting started, the reference pages) and README's usage
  example runs, each in a fresh namespace in a temporary working folder. A block that cannot run in a test (long
  training, files that are not there) is marked by a ``<!-- skip-test -->`` line right above its fence; a block
  that needs a library of an extra (``clients``, ``datasets``) is skipped without it, except under CI (``CI``
  set), where a missing library is a failure.
* Every command line of the docs' shell blocks that runs a script of the repository (``python X.py``, ``bash
  X.sh``, ``ur3-gym-*``) names a file that exists and only flags that its parser defines.
* README.md: at most 150 lines, the figure-eight GIF, the install, main job and test commands that ``.ci/run``
  runs, the docs build, links that resolve, and the leaderboard's headline table as the leaderboard file gives it.

The Sphinx build itself (``python -m sphinx -W -b html docs docs/_build/html``) runs in CI (``.ci/run``).
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import os
import pathlib
import re
import shlex
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"
CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
SKIP_MARK = "<!-- skip-test -->"
SKIP_PREFIX = "<!-- skip-test"  # a shell block's mark says why: <!-- skip-test: the install; .ci/run runs it -->
# Libraries of the extras that `all` leaves out (clients, datasets, video): a block importing one is skipped without
# it, outside CI.
OPTIONAL = {"skrl", "torchrl", "tianshou", "minari", "moviepy", "onnxruntime", "onnx", "ray", "rl_zoo3"}


def _gen_pages():
    spec = importlib.util.spec_from_file_location("ur3_gym_docs_gen_pages", DOCS / "_scripts" / "gen_pages.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sources() -> list[pathlib.Path]:
    """The hand-written Markdown pages of the site (not the build, the scripts or what the build generates)."""
    skip = {"_build", "_generated", "_scripts", "environments", "api", "results"}
    return sorted(p for p in DOCS.rglob("*.md") if not skip & set(p.relative_to(DOCS).parts[:-1]))


# ------------------------------------------------------------------------------------------ the generated pages


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """The generated pages, written into a temporary folder (no GIFs: they are the build's)."""
    out = tmp_path_factory.mktemp("docs")
    pages = _gen_pages().generate(out, gifs=False)
    return out, pages


def _package_env_ids() -> list[str]:
    import gymnasium as gym

    import ur3_gym

    return sorted(set(ur3_gym.ENV_IDS) | {env_id for env_id, spec in gym.registry.items()
                                          if str(spec.entry_point).startswith("ur3_gym")})  # fmt: skip


def test_every_registered_env_id_has_its_page(generated):
    out, pages = generated
    env_ids = _package_env_ids()
    assert env_ids, "no env id registered"
    index = (out / "_generated" / "environments.md").read_text()
    for env_id in env_ids:
        page = out / "environments" / f"{env_id}.md"
        assert page.exists(), f"no page for {env_id}"
        text = page.read_text()
        assert text.startswith(f"# {env_id}\n"), f"{page.name} is not {env_id}'s page"
        for heading in ("## Observation Space", "## Arguments", "## Version History"):
            assert heading in text, f"{page.name} has no {heading!r}"
        assert f"(environments/{env_id}.md)" in index and f"environments/{env_id}\n" in index
    assert sorted(p.stem for p in pages) == env_ids


def test_the_committed_observation_table_is_obs_fields():
    """docs/environments.md holds the observation's table as OBS_FIELDS gives it (it reads on GitHub too)."""
    from ur3_gym.env.observation import OBS_FIELDS, OBS_LAYOUT

    gen_pages = _gen_pages()
    text = (DOCS / "environments.md").read_text()
    section = text[text.index(gen_pages.OBSERVATION_BEGIN) + len(gen_pages.OBSERVATION_BEGIN):
                   text.index(gen_pages.OBSERVATION_END)].strip()  # fmt: skip
    assert section == gen_pages.observation_table().strip(), "run python docs/_scripts/gen_pages.py"
    # And the table says what the layout is, independently of the generator: each field's indices and name.
    rows = [line.split("|")[1:3] for line in section.splitlines()[2:]]
    for field, (index, name) in zip(OBS_FIELDS, rows, strict=False):
        start, stop = OBS_LAYOUT[field.name]
        assert name.strip() == f"`{field.name}`" and index.strip().split("-")[0] == str(start), (field.name, index)
    assert len(rows) == len(OBS_FIELDS) + 1  # and the preview


def test_every_robot_has_its_section(generated):
    from ur3_gym.robots import ROBOTS

    text = (generated[0] / "_generated" / "robots.md").read_text()
    for key, spec in ROBOTS.items():
        assert f"\n## {spec.name}\n" in text, f"no section for {spec.name}"
        assert f'`robot="{key}"`' in text
    assert "```{include} _generated/robots.md" in (DOCS / "robots.md").read_text()


def test_every_controller_has_its_section_and_its_law(generated):
    from ur3_gym import controllers

    gen_pages = _gen_pages()
    text = (generated[0] / "_generated" / "controllers.md").read_text()
    for name in controllers.BUILTIN_CONTROLLERS:
        assert f"\n({name})=\n## `{name}`\n" in text, f"no section for {name}"
        assert name in gen_pages.LAWS, f"docs/_scripts/gen_pages.py LAWS has no law for {name}"
    assert "```{include} _generated/controllers.md" in (DOCS / "controllers.md").read_text()


def test_every_realism_field_has_its_row(generated):
    import dataclasses

    from ur3_gym import realism

    text = (generated[0] / "_generated" / "realism.md").read_text()
    for field in dataclasses.fields(realism.Realism):
        if field.name != "preset":
            assert f"| `{field.name}` |" in text, f"no row for realism field {field.name}"


def test_every_public_module_is_on_an_api_page(generated):
    text = "\n".join(p.read_text() for p in (generated[0] / "api").glob("*.md"))
    for module in _gen_pages().public_modules():
        assert f".. automodule:: {module}\n" in text, f"{module} is on no API page"


# ------------------------------------------------------------------------------------------ the code blocks

_FENCE = re.compile(r"^(?P<indent> *)(?P<fence>`{3,})(?P<info>[^\n`]*)\n(?P<body>.*?)^(?P=indent)(?P=fence)[ \t]*$",
                    re.M | re.S)  # fmt: skip


def _blocks(path: pathlib.Path) -> list[tuple[int, str, str, bool]]:
    """Every fenced block of a page: (line, info string, code, marked skip-test)."""
    text = path.read_text()
    out = []
    for match in _FENCE.finditer(text):
        line = text.count("\n", 0, match.start()) + 1
        before = text[:match.start()].rstrip("\n").rsplit("\n", 1)[-1].strip()
        out.append((line, match.group("info").strip(), match.group("body"), before.startswith(SKIP_PREFIX)))
    return out


def _python_blocks():
    cases = []
    for path in [*_sources(), README]:
        for line, info, code, skip in _blocks(path):
            if info == "python":
                rel = path.relative_to(ROOT)
                cases.append(pytest.param(code, skip, id=f"{rel}:{line}"))
    return cases


def _imported_roots(code: str) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            roots.add(node.module.split(".")[0])
    return roots


@pytest.fixture
def isolated(tmp_path, monkeypatch):
    """A temporary working folder, the repository importable, and the registries and environment as they were."""
    from ur3_gym import controllers
    from ur3_gym.policies.specs import POLICY_KINDS

    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(ROOT))
    monkeypatch.setenv("UR3_GYM_TORCH_THREADS", "1")
    environ = dict(os.environ)
    registered, kinds = dict(controllers.BUILTIN_CONTROLLERS), dict(POLICY_KINDS)
    modules = set(sys.modules)
    yield tmp_path
    controllers.BUILTIN_CONTROLLERS.clear()
    controllers.BUILTIN_CONTROLLERS.update(registered)
    POLICY_KINDS.clear()
    POLICY_KINDS.update(kinds)
    # The repository's example modules a block imported go too: imported again later (the plugin example), they
    # register again. Library modules stay (torch's, for one, cannot be imported twice).
    for name in set(sys.modules) - modules:
        if name == "examples" or name.startswith("examples."):
            del sys.modules[name]
    os.environ.clear()
    os.environ.update(environ)


def test_the_pages_have_python_blocks():
    pages = {param.id.rsplit(":", 1)[0] for param in _python_blocks()}
    for page in ("README.md", "docs/getting_started.md", "docs/guides/evaluation.md", "docs/guides/training.md"):
        assert page in pages, f"{page} has no python block"
    skipped = [param.id for param in _python_blocks() if param.values[1]]
    assert len(skipped) <= 3, f"too many blocks marked {SKIP_MARK}: {skipped}"


@pytest.mark.parametrize("code, skip", _python_blocks())
def test_the_python_block_runs(code, skip, isolated):
    if skip:
        pytest.skip(f"marked {SKIP_MARK}")
    for name in sorted(_imported_roots(code) & OPTIONAL):
        if importlib.util.find_spec(name) is None:
            if CI:
                pytest.fail(f"{name} is not installed (CI installs the clients extra)")
            pytest.skip(f"{name} is not installed (pip install -e '.[clients]')")
    namespace = {"__name__": "__docs__"}
    exec(compile(code, "<docs block>", "exec"), namespace)  # noqa: S102 (the docs' own code)
    for value in list(namespace.values()):
        close = getattr(value, "close", None)
        if callable(close) and type(value).__module__.split(".")[0] in ("gymnasium", "ur3_gym", "skrl", "torchrl"):
            try:
                close()
            except Exception:  # noqa: BLE001 (closing twice is the block's business)
                pass


# ------------------------------------------------------------------------------------------ the command lines


def _command_lines(path: pathlib.Path) -> list[tuple[str, int, str]]:
    """The command lines of a page's shell blocks (fenced bash/sh/console, or README's indented ones)."""
    out = []
    for line, info, code, _ in _blocks(path):
        if info in ("bash", "sh", "shell", "console"):
            text = code.replace("\\\n", " ")
            out += [(str(path.relative_to(ROOT)), line, cmd) for cmd in text.splitlines() if cmd.strip()]
    return out


def _parser_flags(script: str) -> set[str] | None:
    """The option strings of a script's parser (its own ``build_parser``, or the package's it runs)."""
    package = {"baselines/evaluate.py": "ur3_gym.evaluation.cli", "ur3-gym-evaluate": "ur3_gym.evaluation.cli",
               "train.py": "ur3_gym.training.cli", "ur3-gym-train": "ur3_gym.training.cli",
               "ur3-gym-export": "ur3_gym.policies.cli"}  # fmt: skip
    if script in package:
        module = importlib.import_module(package[script])
    else:
        source = (ROOT / script).read_text()
        if "def build_parser(" not in source:
            return None
        spec = importlib.util.spec_from_file_location(f"docs_cli_{pathlib.Path(script).stem}", ROOT / script)
        module = importlib.util.module_from_spec(spec)
        sys.path.insert(0, str((ROOT / script).parent))
        try:
            spec.loader.exec_module(module)
        finally:
            sys.path.remove(str((ROOT / script).parent))
    return set(module.build_parser()._option_string_actions)


def _commands():
    found = []
    for path in [*_sources(), README]:
        for page, line, cmd in _command_lines(path):
            for part in re.split(r"&&|;|\|", cmd.split("  #")[0]):
                words = shlex.split(part.replace("...", ""), comments=True)
                while words and re.match(r"^[A-Z_]+=", words[0]):
                    words = words[1:]  # RAY_ADDRESS=... python ...
                if len(words) >= 2 and words[0] in ("python", "bash") and not words[1].startswith("-"):
                    found.append((f"{page}:{line}", words[1], words[2:]))
                elif words and words[0].startswith("ur3-gym-"):
                    found.append((f"{page}:{line}", words[0], words[1:]))
    return found


def test_the_docs_have_command_lines():
    scripts = {script for _, script, _ in _commands()}
    assert {"baselines/evaluate.py", "train.py", "baselines/leaderboard.py"} <= scripts


def test_every_command_line_names_a_script_and_its_flags():
    flags_of: dict[str, set[str] | None] = {}
    wrong = []
    for where, script, args in _commands():
        if not script.startswith("ur3-gym-") and not (ROOT / script).is_file():
            wrong.append(f"{where}: {script} does not exist")
            continue
        if script.endswith(".sh"):
            continue
        if script not in flags_of:
            flags_of[script] = _parser_flags(script)
        flags = {a.split("=", 1)[0] for a in args if a.startswith("--")}
        known = flags_of[script]
        if known is None:  # a parser built inside main(): its flags are in the script's source
            source = (ROOT / script).read_text()
            missing = sorted(f for f in flags if f'"{f}"' not in source)
        else:
            missing = sorted(flags - known)
        if missing:
            wrong.append(f"{where}: {script} has no {missing}")
    assert not wrong, "\n".join(wrong)


# ------------------------------------------------------------------------------------------ the shell blocks run

SHELL = ("bash", "sh", "shell", "console")
# What a command of the docs gets here so that it runs in seconds: a training run the documented one, shorter (a
# flag it gives is replaced, one it does not is added), and evaluate.py without its plots (drawn by other tests).
# Everything else runs as written.
RL_BUDGET = {"--timesteps": "2048"}
STUDENT_BUDGET = {"--rounds": "1", "--fit-steps": "20", "--validation-size": "2", "--n-envs": "8",
                  "--steps-per-round": "20"}  # fmt: skip
BUDGET = {
    "examples/skrl_ppo.py": {"--timesteps": "512"},
    "rl_zoo3.train": {"-n": "256", "--eval-freq": "-1"},
    "baselines/evaluate.py": {"--no-plots": None},
}
# The repository as a user's checkout has it: the blocks run in a scratch folder holding links to these.
# What a command needs beyond `all` (an extra's library): outside CI, the page is skipped without it.
NEEDS = {"skrl_ppo": "skrl", "rl_zoo3": "rl_zoo3", "collect.py": "minari"}
CHECKOUT = ("baselines", "benchmarks", "docs", "examples", "train.py", "ur3_gym", "assets", "pyproject.toml")


def _budget_for(words: list[str]) -> dict[str, str | None]:
    """The flags a command (its words after ``python``) gets here, by script; none for an unknown script."""
    if words[:1] == ["train.py"]:
        algo = words[words.index("--algo") + 1] if "--algo" in words else None
        return STUDENT_BUDGET if algo in ("bc", "dagger") else RL_BUDGET
    if words[:2] == ["-m", "rl_zoo3.train"]:
        return BUDGET["rl_zoo3.train"]
    return BUDGET.get(words[0], {}) if words else {}


def _with_budget(words: list[str]) -> list[str]:
    """``words`` (a ``python ...`` command) with the small budget of its script."""
    args = list(words)
    for flag, value in _budget_for(args[1:]).items():
        if flag in args:
            if value is not None:
                args[args.index(flag) + 1] = value
        else:
            args += [flag] if value is None else [flag, value]
    return args


def _shell_script(code: str) -> str:
    """A shell block as the bash script that runs here: each ``python`` command with its small budget."""
    lines = []
    for line in code.replace("\\\n", " ").splitlines():
        if not line.strip():
            continue
        parts = []
        for part in re.split(r"(&&|;)", line):
            words = shlex.split(part, comments=True) if part not in ("&&", ";") else None
            if words is None:
                parts.append(part)
            elif words and words[0] == "python":
                parts.append(shlex.join(_with_budget(words)))
            else:
                parts.append(shlex.join(words))
        lines.append(" ".join(p for p in parts if p.strip()))
    return "set -euo pipefail\n" + "\n".join(lines) + "\n"


def _shell_pages():
    cases = []
    for path in [README, *_sources()]:
        blocks = [(line, code, skip) for line, info, code, skip in _blocks(path) if info in SHELL]
        if blocks and not all(skip for _, _, skip in blocks):
            cases.append(pytest.param(path, blocks, id=str(path.relative_to(ROOT))))
    return cases


def test_the_budget_shortens_training_and_keeps_the_rest():
    assert _with_budget(shlex.split("python train.py --algo ppo --timesteps 300000 --out x")) == shlex.split(
        "python train.py --algo ppo --timesteps 2048 --out x")  # fmt: skip
    student = _with_budget(shlex.split("python train.py --algo dagger --rounds 6 --out y"))
    assert student[student.index("--rounds") + 1] == "1" and "--timesteps" not in student
    assert _with_budget(["python", "baselines/collect.py", "--suite", "test"]) == [
        "python", "baselines/collect.py", "--suite", "test"]  # fmt: skip
    script = _shell_script("ur3-gym-export a.zip b.onnx\npython baselines/evaluate.py --env X \\\n    --out r  # c\n")
    assert script.splitlines()[1:] == ["ur3-gym-export a.zip b.onnx", "python baselines/evaluate.py --env X --out r "
                                       "--no-plots"]  # fmt: skip


@pytest.mark.parametrize("path, blocks", _shell_pages())
def test_the_shell_blocks_of_a_page_run_in_order(path, blocks, tmp_path):
    """Every shell block of the page not marked skip-test, in page order, in one scratch checkout, as a user would."""
    work = tmp_path / "checkout"
    work.mkdir()
    for name in CHECKOUT:
        (work / name).symlink_to(ROOT / name)
    bin_dir = str(pathlib.Path(sys.executable).parent)  # python, ur3-gym-export: the test's environment's
    env = {**os.environ, "PATH": bin_dir + os.pathsep + os.environ.get("PATH", ""), "UR3_GYM_TORCH_THREADS": "1",
           "MINARI_DATASETS_PATH": str(tmp_path / "minari"), "MPLBACKEND": "Agg", "PYTHONPATH": str(work)}
    for word, module in NEEDS.items():
        if any(word in code for _, code, skip in blocks if not skip) and importlib.util.find_spec(module) is None:
            if CI:
                pytest.fail(f"{module} is not installed (CI installs every extra)")
            pytest.skip(f"{module} is not installed (its extra: pip install -e '.[clients]')")
    ran = 0
    for line, code, skip in blocks:
        if skip:
            continue
        script = _shell_script(code)
        run = subprocess.run(["bash", "-c", script], cwd=work, env=env, capture_output=True, text=True, timeout=900)
        assert run.returncode == 0, (f"{path.relative_to(ROOT)}:{line} failed (status {run.returncode}):\n{script}\n"
                                     f"--- stdout\n{run.stdout[-3000:]}\n--- stderr\n{run.stderr[-3000:]}")
        ran += 1
    assert ran
    # What the commands wrote into the checkout, .gitignore keeps out of a commit.
    written = sorted(p.name + "/" * p.is_dir() for p in work.iterdir() if p.name not in CHECKOUT)
    tracked = [name for name in written if subprocess.run(["git", "check-ignore", "-q", "--no-index", name],
                                                          cwd=ROOT).returncode != 0]  # fmt: skip
    assert not tracked, f"{path.relative_to(ROOT)}'s commands write {tracked}, which .gitignore does not cover"


def test_every_skipped_shell_block_says_why():
    unexplained = []
    for path in [README, *_sources()]:
        text = path.read_text()
        for match in _FENCE.finditer(text):
            if match.group("info").strip() not in SHELL:
                continue
            before = text[:match.start()].rstrip("\n").rsplit("\n", 1)[-1].strip()
            if before.startswith(SKIP_PREFIX) and not re.match(r"<!-- skip-test: \S.* -->$", before):
                unexplained.append(f"{path.relative_to(ROOT)}: {before}")
    assert not unexplained, "a skipped shell block needs a reason (<!-- skip-test: why -->):\n" + "\n".join(unexplained)


# ------------------------------------------------------------------------------------------ the README


INSTALL = 'python -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 && pip install -e ".[all]"'
MAIN_JOB = "python baselines/evaluate.py"
TESTS = "python -m pytest -q"
DOCS_BUILD = "python -m sphinx -W -b html docs docs/_build/html"


def test_the_readme_is_a_short_front_page():
    text = README.read_text()
    assert len(text.splitlines()) <= 150, f"README.md has {len(text.splitlines())} lines (at most 150)"
    assert "docs/_static/figure_eight.gif" in text and (DOCS / "_static" / "figure_eight.gif").is_file()
    for command in (INSTALL, MAIN_JOB, TESTS, DOCS_BUILD):
        assert command in text, f"README.md does not give {command!r}"
    assert "MIT" in text and "@software{" in text  # licence and citation


def test_the_citation_gives_the_package_version():
    import ur3_gym

    for path in (README, DOCS / "index.md"):
        assert re.search(r"version\s*=\s*\{" + re.escape(ur3_gym.__version__) + r"\}", path.read_text()), path.name


def test_ci_runs_the_readme_commands_and_the_docs_build():
    ci = (ROOT / ".ci" / "run").read_text()
    install = INSTALL.split("&& ", 2)[2]  # the venv is CI's own
    lines = [line.strip() for line in ci.splitlines() if not line.lstrip().startswith("#")]
    assert install in lines, "CI does not run the README's install command"
    assert TESTS in lines, "CI does not run the README's test command"
    assert 'pip install -e ".[docs]"' in lines and DOCS_BUILD in lines
    assert lines.index('pip install -e ".[docs]"') > lines.index(install)


def test_the_readme_and_the_pages_link_to_files_that_exist():
    link = re.compile(r"\]\((?!https?:|#|mailto:)([^)\s#]+)(?:#[^)]*)?\)")
    missing = []
    for path in [README, *_sources()]:
        text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
        for target in link.findall(text):
            if not (path.parent / target).exists() and not (path.parent / target).with_suffix(".md").exists():
                if (("environments/" in target or target.startswith(("api/", "results/")))
                        and target.endswith(".md")):
                    continue  # generated by the build (gen_pages: the env pages, the API reference, results)
                missing.append(f"{path.relative_to(ROOT)}: {target}")
    assert not missing, "\n".join(missing)


def test_the_readme_headline_table_is_the_leaderboards():
    table = _gen_pages().headline_table(ROOT / "baselines" / "results" / "leaderboard" / "leaderboard.json")
    assert table.strip() in README.read_text(), f"README.md's headline table is not the leaderboard's:\n{table}"
    assert "```{include} _generated/headline.md" in (DOCS / "results.md").read_text()
