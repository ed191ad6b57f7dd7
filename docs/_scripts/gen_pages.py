"""Write the documentation's generated pages from the project's registries and result files.

Run by ``docs/conf.py`` before every build (so the pages follow the code), or by hand::

    python docs/_scripts/gen_pages.py                      # docs/environments/ and docs/_generated/
    python docs/_scripts/gen_pages.py --readme-gif docs/_static/figure_eight.gif

What it writes, each from one source of truth:

* ``environments/<env id>.md``: one page per registered id (``ur3_gym.ENV_IDS``), as Gymnasium's pages are:
  the ``gym.make`` line, the spaces, the env docstring's sections, the observation table of
  ``ur3_gym.env.observation.OBS_FIELDS``, every argument of ``ur3_gym.env.options.ENV_OPTIONS``, and a GIF of
  the adaptive DLS tracking the task's fixed reference, rendered by the project (kinematic backend).
* ``_generated/robots.md``: the DH table and limits of every model of ``ur3_gym.robots.ROBOTS``.
* ``_generated/controllers.md``: every controller of ``ur3_gym.controllers.BUILTIN_CONTROLLERS``: its law,
  its arguments and its compute per step (from ``baselines/results/leaderboard/leaderboard.json``).
* ``_generated/realism.md``: every field of ``ur3_gym.realism.Realism`` with its unit, default, typical
  figure and the source of that figure (the table of ``docs/design.md``).
* ``api/``: one autodoc page per unit of the package (every module without a leading underscore).
* ``results/*.md``: ``baselines/RESULTS.md`` as one page per view, each table fitted to the text column with its
  CSV beside it, each plot a figure (``docs/_scripts/results_pages.py``); ``results/leaderboard.md`` and
  ``_generated/static/board-data.js``, the interactive table of the stored boards (``board_pages.py``);
  ``results/agents.md`` and ``results/agents/*``, a card per agent of the board (``card_pages.py``).
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import math
import os
import pathlib
import re
import sys
import textwrap

DOCS = pathlib.Path(__file__).resolve().parent.parent
ROOT = DOCS.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# The GIFs: a classical controller on the task's fixed reference, drawn by PyBullet's TinyRenderer.
GIF_POLICY = "clik-adaptive-dls"
GIF_RENDER_SIZE = (480, 360)
GIF_SIZE = (320, 240)  # the GIF's frames: the smallest 4:3 box around the arm and its path over the episode
GIF_BACKGROUND = ((255, 255, 255), (215, 215, 215))  # TinyRenderer's sky and floor
GIF_FRAMES = 60

# Each controller's law, as LaTeX (MathJax), by registry name. ``e`` is the observed pose error (position,
# then the quaternion error's vector part), ``v_d`` the desired twist over the next period, ``K`` the gain.
# A controller registered without its law here fails tests/test_docs.py.
LAWS: dict[str, str] = {
    "analytic-ik": r"\dot q_k = \frac{\mathrm{IK}_{\text{nearest}}\big(T_d(t_{k+1});\, q_k\big) - q_k}{\Delta t}",
    "clik-pinv": r"\dot q = J^{+}(q)\,\big(v_d + K e\big)",
    "clik-transpose": r"\dot q = J^{T}(q)\,K e",
    "clik-dls": r"\dot q = J^{T}(q)\,\big(J(q) J^{T}(q) + \lambda^{2} I\big)^{-1}\big(v_d + K e\big)",
    "clik-adaptive-dls": r"\begin{aligned} \dot q &= \sum_{i=1}^{6} \frac{\sigma_i}{\sigma_i^{2} + \lambda^{2}}\, "
                         r"v_i u_i^{T} \big(v_d + K e\big), \\ \lambda^{2} &= \begin{cases} \lambda_{\max}^{2}"
                         r"\big(1 - (\sigma_{\min}/\varepsilon)^{2}\big) & \sigma_{\min} < \varepsilon \\ 0 & "
                         r"\text{else} \end{cases} \end{aligned}",
    "clik-delay-compensated": r"\begin{aligned} \hat q &= q + \sum_{m \ge 1} w_m\, \dot q_{k-m}, \\ \hat e &= e + "
                              r"\begin{bmatrix} v_{d,p}\,\tau - (J \Delta q)_p \\ \tfrac12\big(v_{d,o}\,\tau - "
                              r"(J \Delta q)_o\big)\end{bmatrix}, \\ \dot q &= J^{\#}(\hat q)\,\big(\hat v_d + K "
                              r"\hat e\big) \end{aligned}",
    "mpc": r"\begin{aligned} \min_{u_0, \dots, u_{H-1}} \; & \sum_{j=1}^{H} \big\| c_j - J_j\,(q_j - \bar q_j)"
           r"\big\|_{W}^{2} + \ell^{2} \sum_{j=0}^{H-1} \Big(\rho\,\|u_j - u_{j-1}\|^{2} + \sigma\,\|u_j - 2 u_{j-1}"
           r" + u_{j-2}\|^{2}\Big) \\ \text{s.t.} \; & \begin{bmatrix} q_{j+1} \\ v_{j+1} \end{bmatrix} = \Phi "
           r"\begin{bmatrix} q_j \\ v_j \end{bmatrix} + G_{\text{old}}\, u_{j-m-1} + G_{\text{new}}\, u_{j-m}, \\ "
           r"& |u_j| \le \dot q_{\max}, \quad |v_{j+1} - v_j| \le a_{\max} \Delta t, \quad q_{\min} \le q_j \le "
           r"q_{\max}, \\ c_j &= \begin{bmatrix} p_d(t_{k+j}) - \hat p(\bar q_j) \\ \log\big(R_d(t_{k+j})\, "
           r"\hat R(\bar q_j)^{T}\big) \end{bmatrix}, \quad W = \mathrm{diag}(1, 1, 1, w^{2}, w^{2}, w^{2}), \quad "
           r"\dot q_k = u_0^{*} \end{aligned}",
}
# What each law's symbols are, beside the common ones.
LAW_NOTES: dict[str, str] = {
    "analytic-ik": "the nearest of the eight analytic solutions to the measured joints, reached in one control "
                   "period ($\\dot q_k = 0$ where $T_d(t_{k+1})$ has no solution within the limits); open loop (it "
                   "never reads the observed flange pose or error).",
    "clik-pinv": "$J^{+}$ is the Moore-Penrose pseudo-inverse of the geometric Jacobian (the report's inverse "
                 "Jacobian).",
    "clik-transpose": "no feedforward term: the transpose maps the weighted error only (the report's transpose "
                      "Jacobian).",
    "clik-dls": "damped least squares with a constant damping $\\lambda$ (`damping`, in metres).",
    "clik-adaptive-dls": "$J = U \\Sigma V^{T}$ (SVD); the damping grows only where the smallest singular "
                         "value falls below $\\varepsilon$ (`eps`): the pseudo-inverse elsewhere "
                         "(Maciejewski-Klein, Chiaverini).",
    "clik-delay-compensated": "a Smith predictor of a command delay $\\tau$ (`delay`): $w_m$ is the time each "
                              "command still in flight acts before $t_k + \\tau$, $\\Delta q = \\hat q - q$, "
                              "$J^{\\#}$ the adaptive DLS inverse above and $\\hat v_d$ the desired twist "
                              "extrapolated to the period the command will act in; with $\\tau = 0$ it is "
                              "`clik-adaptive-dls`.",
}


# ------------------------------------------------------------------------------------------------ helpers


def doc_sections(doc: str) -> tuple[str, dict[str, str]]:
    """A Gymnasium-style docstring split at its ``## Heading`` lines: (summary, {heading: dedented text})."""
    first, _, rest = (doc or "").partition("\n")
    sections: dict[str, list[str]] = {}
    current = None
    for line in textwrap.dedent(rest).splitlines():
        if line.startswith("## "):
            current = line[3:].strip()
            sections[current] = []
        elif current is not None:
            sections[current].append(line)
    return first.strip(), {k: "\n".join(v).strip() for k, v in sections.items()}


def google_section(doc: str, name: str) -> dict[str, str]:
    """The entries of a Google-style section (``Args:``, ``Attributes:``) of a docstring: {name: text}."""
    lines = textwrap.dedent("\n".join((doc or "").splitlines()[1:])).splitlines()
    out: dict[str, str] = {}
    inside, key = False, None
    for line in lines:
        if line.strip() == f"{name}:":
            inside = True
            continue
        if not inside:
            continue
        if line and not line.startswith(" "):
            break
        match = re.match(r"^    (\w+)(?: \(.*?\))?: (.*)$", line)
        if match:
            key = match.group(1)
            out[key] = match.group(2).strip()
        elif key and line.strip():
            out[key] += " " + line.strip()
        elif not line.strip() and out:
            key = None
    return out


def first_paragraph(doc: str) -> str:
    """The docstring's body after its summary line, up to its first Google section, as one paragraph each."""
    body = textwrap.dedent("\n".join((doc or "").splitlines()[1:])).strip()
    kept = []
    for block in body.split("\n\n"):
        if re.match(r"^(Args|Attributes|Returns|Raises|Yields|Example|Examples):", block.strip()):
            break
        kept.append(" ".join(line.strip() for line in block.splitlines()))
    return "\n\n".join(kept)


def cell(text) -> str:
    """Text fit for one cell of a Markdown pipe table."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def table(header: list[str], rows: list[list], breakable: bool = False) -> str:
    """A Markdown pipe table; ``breakable``: its long tokens get break points (``results_pages.breakable``).

    The site's tables are breakable, so that they wrap within the text column; the tables that README.md and the
    committed pages hold as text are not (they read on GitHub as they are).
    """
    wrap = _results_module().breakable if breakable else (lambda text: text)
    lines = ["| " + " | ".join(wrap(cell(h)) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(wrap(cell(v)) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def fmt(value: float, digits: int = 5) -> str:
    """A number as a short string (``0.24365``, ``-1.5708``, ``0``)."""
    text = f"{value:.{digits}g}"
    return "0" if text in ("-0", "0") else text


def write(path: pathlib.Path, text: str) -> None:
    """Write ``text`` to ``path`` only if it changed (Sphinx then rereads only what changed)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


# ------------------------------------------------------------------------------------------------ the GIFs


def render_gif(env_id: str, path: pathlib.Path, policy: str = GIF_POLICY, frames: int = GIF_FRAMES) -> pathlib.Path:
    """Run ``policy`` on ``env_id``'s fixed reference (kinematic backend) and save about ``frames`` frames.

    The frames are PyBullet's TinyRenderer's (``render_mode="rgb_array"``, 480 x 360), cropped to the smallest 4:3
    box that holds the arm and the drawn path in every frame (``crop_box``), scaled to 320 x 240 and written by
    ``ur3_gym.video.save_gif`` at the rate that plays the episode in real time.
    """
    import gymnasium as gym
    import numpy as np
    from PIL import Image

    from ur3_gym import controllers, video

    env = gym.make(env_id, sim="kinematic", render_mode="rgb_array", render_size=GIF_RENDER_SIZE)
    try:
        controller = controllers.make(policy, env)
        obs, _ = env.reset(seed=0)
        n_steps = env.unwrapped.n_steps
        every = max(1, math.ceil(n_steps / frames))
        shots = [env.render()]
        for k in range(1, n_steps + 1):
            action, _ = controller.predict(obs)
            obs, _, terminated, truncated, _ = env.step(action)
            if k % every == 0 or terminated or truncated:
                shots.append(env.render())
            if terminated or truncated:
                break
        fps = env.unwrapped.control_freq / every
    finally:
        env.close()
    box = crop_box(shots)
    frames_out = [np.asarray(Image.fromarray(shot).crop(box).resize(GIF_SIZE, Image.LANCZOS)) for shot in shots]
    return video.save_gif(frames_out, path, fps=fps)


def crop_box(shots, margin: int = 10) -> tuple[int, int, int, int]:
    """The crop of a GIF's frames: (left, top, right, bottom) of the smallest box around the arm and its path.

    The box has the aspect of ``GIF_SIZE`` (and at least its size), holds every pixel that is not background in any
    frame with ``margin`` pixels around it, and lies inside the frame.
    """
    import numpy as np

    height, width = shots[0].shape[:2]
    stack = np.asarray(shots, dtype=np.int16)
    foreground = np.ones(stack.shape[:-1], dtype=bool)
    for colour in GIF_BACKGROUND:
        foreground &= np.abs(stack - np.asarray(colour, dtype=np.int16)).max(axis=-1) > 12
    rows, cols = np.nonzero(foreground.any(axis=0))
    if rows.size == 0:
        return 0, 0, width, height
    top, bottom = max(0, rows.min() - margin), min(height, rows.max() + 1 + margin)
    left, right = max(0, cols.min() - margin), min(width, cols.max() + 1 + margin)
    aspect = GIF_SIZE[0] / GIF_SIZE[1]
    box_w = max(right - left, round((bottom - top) * aspect), GIF_SIZE[0])
    box_w = min(box_w, width, round(height * aspect))
    box_h = round(box_w / aspect)
    cx, cy = (left + right) / 2, (top + bottom) / 2
    x0 = int(min(max(0, round(cx - box_w / 2)), width - box_w))
    y0 = int(min(max(0, round(cy - box_h / 2)), height - box_h))
    return x0, y0, x0 + box_w, y0 + box_h


# ------------------------------------------------------------------------------------------------ env pages


def _space(space) -> str:
    return f"Box({space.shape}, {space.dtype})"


OBSERVATION_BEGIN = "<!-- BEGIN GENERATED (python docs/_scripts/gen_pages.py): the observation, OBS_FIELDS -->"
OBSERVATION_END = "<!-- END GENERATED -->"


def observation_table() -> str:
    """The observation's layout as a Markdown table: one row per field of ``OBS_FIELDS``, then the preview."""
    from ur3_gym.env.observation import OBS_FIELDS, OBS_LAYOUT, OBS_SIZE, PREVIEW_POSE_SIZE
    from ur3_gym.robots import UR3_SPEC

    rows = []
    for field in OBS_FIELDS:
        start, stop = OBS_LAYOUT[field.name]
        index = str(start) if stop - start == 1 else f"{start}-{stop - 1}"
        bound = field.bound_for(UR3_SPEC)
        bound_text = fmt(float(bound[0]), 4) if (bound == bound[0]).all() else \
            "(" + ", ".join(fmt(b, 4) for b in bound) + ")"
        bounds = f"[0, {bound_text}]" if field.non_negative else f"±{bound_text}"
        rows.append([index, f"`{field.name}`", field.description, field.unit, bounds,
                     fmt(field.scale, 4)])
    rows.append([f"{OBS_SIZE}-{OBS_SIZE}+{PREVIEW_POSE_SIZE}k-1", "preview",
                 "with `preview_steps` = k > 0 only: the k desired poses after the next control instant "
                 "(position, then quaternion, each)", "m, -", "", ""])
    return table(["Index", "Field", "Observation", "Unit", "Bounds (UR3)", "Training scale"], rows)


def write_observation_table(page: pathlib.Path = DOCS / "environments.md") -> None:
    """Write ``observation_table`` into the committed page between its markers, so that it reads on GitHub too."""
    from ur3_gym.evaluation.reports import write_generated_section

    write_generated_section(page, OBSERVATION_BEGIN, OBSERVATION_END, [observation_table()])


# The env pages' maths (MathJax), beside the docstring's prose: the reward of ``ur3_gym.env.laws.reward``, the
# start of ``TrackingCore.reset``, the termination of ``laws.joint_limit_violation`` and the on-track test of
# ``laws.success`` (<= both thresholds), written from them: a change of one of those laws changes these lines too.
REWARD_MATH = (r"r_k = -\big(\lVert e_p(t_k) \rVert + w\, e_o(t_k)\big), \qquad e_p = p_d - p, \qquad "
               r"e_o = \angle\big(R_d\, R^{T}\big)")
START_MATH = (r"q_0 = \mathrm{IK}_{\text{nearest}}\big(T_d(0);\; q_{\text{home}}\big) + \delta, \qquad "
              r"\delta_i \sim \mathcal{U}(-\eta, \eta), \qquad \dot q_0 = 0")
SUCCESS_MATH = (r"\text{on track}_k \iff \lVert e_p(t_k) \rVert \le \varepsilon_p \;\wedge\; e_o(t_k) \le "
                r"\varepsilon_o, \qquad \text{success} \iff \text{on track}_k \;\; \forall k \le n \;\wedge\; "
                r"\text{not terminated}")
TERMINATION_MATH = r"\exists i:\; q_i \notin [q_{\min,i},\, q_{\max,i}]"
# The joints, as the UR manuals name them (the URDF's JOINT_NAMES without "_joint").
JOINT_LABELS = ("base (shoulder pan)", "shoulder (lift)", "elbow", "wrist 1", "wrist 2", "wrist 3")


def short_type(annotation) -> str:
    """A type as a reader writes it: ``str | RobotSpec``, ``tuple[int, int]`` (no module paths)."""
    text = getattr(annotation, "__name__", None) if isinstance(annotation, type) else None
    text = text or str(annotation).replace("typing.", "")
    return re.sub(r"\b(?:[a-z_][\w]*\.)+([A-Z]\w*)", r"\1", text).replace("NoneType", "None")


def reader_default(value) -> str:
    """A default as a reader writes it: ``5 deg`` for ``0.0872664...``, ``0.005`` for 0.005, ``"ur3"``."""
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, float) and value:
        degrees = math.degrees(value)
        # An angle a reader set in degrees: a whole number of them, whose radians need more than 6 digits.
        if abs(degrees - round(degrees)) < 1e-9 and float(f"{value:.6g}") != value:
            return f"{round(degrees)} deg"
        return f"`{fmt(value, 6)}`"
    return f"`{value!r}`"


def _bullets(text: str) -> dict[str, str]:
    """A docstring section's ``* Name: text`` bullets: {name: text} (the continuation lines joined)."""
    out: dict[str, str] = {}
    key = None
    for line in text.splitlines():
        match = re.match(r"^\* (\w[\w ]*?): (.*)$", line)
        if match:
            key = match.group(1)
            out[key] = match.group(2).strip()
        elif key and line.strip():
            out[key] += " " + line.strip()
    return out


def _sentence(text: str) -> str:
    return text[:1].upper() + text[1:]


def action_table(spec) -> str:
    """The action space as Gymnasium's pages give it: one row per joint, its range and what it commands."""
    from ur3_gym.robots.urdf import JOINT_NAMES

    rows = [[i, JOINT_LABELS[i], f"`{JOINT_NAMES[i]}`", "[-1, 1]", f"±{fmt(spec.qd_max[i], 4)} rad/s",
             f"[{fmt(math.degrees(spec.q_min[i]), 4)}, {fmt(math.degrees(spec.q_max[i]), 4)}] deg"]
            for i in range(6)]
    return table(["Index", "Joint", "URDF joint", "Action range", "Velocity at ±1 (UR3)", "Position limits (UR3)"],
                 rows, breakable=True)


def arguments_table() -> str:
    """Every argument of ``ENV_OPTIONS``: name, short type, the default as a reader writes it, description."""
    from ur3_gym.env import options as env_options

    rows = [[f"`{option.name}`", f"`{short_type(option.annotation)}`", reader_default(option.default), option.doc]
            for option in env_options.ENV_OPTIONS]
    scalar = [f"`{option.name}`" for option in env_options.ENV_OPTIONS if not option.vector]
    note = ("Every argument applies to the vector env too." if not scalar else
            f"Every argument but {', '.join(scalar)} applies to the vector env too.")
    return table(["Argument", "Type", "Default", "Description"], rows, breakable=True) + "\n\n" + note


def env_page(env_id: str, gif: str | None) -> str:
    """The page of one registered env id, in the order of Gymnasium's env pages.

    The docstring gives the prose; the spaces, the per-joint action table, the maths of the reward, the start, the
    episode's end and success, and the arguments come from the code (``ENV_OPTIONS``, ``OBS_FIELDS``, the
    robot's spec), so that the page cannot drift from the env.
    """
    import gymnasium as gym

    from ur3_gym.env import options as env_options
    from ur3_gym.env.single import ENV_CLASSES
    from ur3_gym.robots import UR3_SPEC

    cls = ENV_CLASSES[env_id]
    task = cls.task
    summary, sections = doc_sections(cls.__doc__)
    env = gym.make(env_id, sim="kinematic")
    try:
        action_space, observation_space = env.action_space, env.observation_space
        n_steps, dt = env.unwrapped.n_steps, env.unwrapped.dt
    finally:
        env.close()
    spec = gym.spec(env_id)
    defaults = {option.name: option.default for option in env_options.ENV_OPTIONS}
    out = [f"# {env_id}", "", f"{summary}", ""]
    if gif:
        out += [f"```{{figure}} {gif}", ":alt: " + f"{GIF_POLICY} tracking the fixed reference of {env_id}",
                ":width: 320px", "",
                f"`{GIF_POLICY}` tracking the fixed reference (kinematic backend, rendered by PyBullet's "
                f"TinyRenderer; `python docs/_scripts/gen_pages.py` draws it).", "```", ""]
    out += [
        table(["", ""], [
            ["Action space", f"`Box(-1.0, 1.0, {action_space.shape}, {action_space.dtype})`"],
            ["Observation space", f"`{_space(observation_space)}` (bounds from `OBS_FIELDS`)"],
            ["Make", f'`gym.make("{env_id}")`'],
            ["Vector env", f'`gym.make_vec("{env_id}", num_envs=N, vectorization_mode="vector_entry_point", '
                           'sim="kinematic")`'],
            ["Entry points", f"`{spec.entry_point}`, `{spec.vector_entry_point}`"],
            ["Task", f"`{type(task).__module__}.{type(task).__name__}` (`{task.name}`)"],
            ["Fixed reference", f"{task.default_duration:g} s on the UR3: {n_steps} steps of {dt:g} s"],
        ]),
        "",
        "```python",
        "import gymnasium as gym",
        "import ur3_gym  # registers the ids",
        "",
        '# sim: "pybullet" (the default), "mujoco" or "kinematic"',
        f'env = gym.make("{env_id}", sim="kinematic")',
        "```",
        "",
    ]
    if "Description" in sections:
        out += ["## Description", "", sections["Description"], ""]
    out += ["## Action Space", "", sections.get("Action Space", ""), "",
            "Action $a_i$ commands joint $i$'s velocity $\\dot q_i = a_i\\, \\dot q_{\\max,i}$ (the robot's "
            "`RobotSpec.qd_max`); the UR3's:", "", action_table(UR3_SPEC), ""]
    # The observation: the docstring's prose without its table, then the full table of OBS_FIELDS.
    prose = "\n".join(line for line in sections.get("Observation Space", "").splitlines()
                      if not line.lstrip().startswith("|"))
    prose = re.sub(r"\n{3,}", "\n\n", prose).strip()
    out += ["## Observation Space", "", prose, "", observation_table(), ""]
    w = defaults["orientation_weight"]
    out += ["## Rewards", "", "$$", REWARD_MATH, "$$", "",
            f"after each step $k$, with $p_d, R_d$ the desired position and orientation at $t_k$, $p, R$ the "
            f"flange's (the true pose, whatever the observation sees), $\\angle$ the angle of a rotation [rad] and "
            f"$w$ = `orientation_weight` (default {fmt(w)} m/rad).", ""]
    rewards = sections.get("Rewards", "")
    info = rewards.find("``info`` carries")
    if info >= 0:
        out += [rewards[info:], ""]
    eta = defaults["init_noise"]
    out += ["## Starting State", "", "$$", START_MATH, "$$", "",
            f"with $\\eta$ = `init_noise` (default {fmt(eta)} rad).", "", sections.get("Starting State", ""), ""]
    ends = _bullets(sections.get("Episode End", ""))
    out += ["## Episode End", "", "### Termination", "", "$$", TERMINATION_MATH, "$$", "",
            _sentence(ends.get("Termination", sections.get("Episode End", ""))), "", "### Truncation", "",
            _sentence(ends.get("Truncation", "")), "",
            "### Success", "", "$$", SUCCESS_MATH, "$$", "",
            f"with $\\varepsilon_p$ = `success_position_threshold` (default "
            f"{fmt(defaults['success_position_threshold'] * 1e3)} mm) and $\\varepsilon_o$ = "
            f"`success_orientation_threshold` (default {reader_default(defaults['success_orientation_threshold'])}); "
            "`info[\"is_success\"]` on the last step.", ""]
    out += ["## Arguments", "",
            "Keyword arguments of `gym.make` (one row each of `ur3_gym.env.options.ENV_OPTIONS`; each is checked "
            "for its type and range, and an unknown one is a TypeError naming its close matches):", "",
            arguments_table(), ""]
    for heading, text in sections.items():
        if heading not in ("Description", "Action Space", "Observation Space", "Rewards", "Starting State",
                           "Episode End", "Arguments", "Version History"):
            out += [f"## {heading}", "", text, ""]
    out += ["## Version History", "", sections.get("Version History", f"* v{task.version}"), "",
            f"An id's version is `Task.version` (here v{task.version}): a change of the observation, the action or "
            "the reward semantics bumps it, and the old id keeps the old semantics "
            "([Environments](../environments.md), \"Env versions\").", ""]
    return "\n".join(out)


def env_index(env_ids, gifs: dict[str, bool] | None = None) -> str:
    """The gallery, the table and the toctree of the env pages (included by ``docs/environments.md``).

    Args:
        env_ids: The registered ids.
        gifs: Which ids have their GIF (``environments/<id>.gif``); the gallery shows those.
    """
    from ur3_gym.env.single import ENV_CLASSES

    out = []
    shown = [env_id for env_id in env_ids if (gifs or {}).get(env_id)]
    if shown:
        # The gallery: each GIF a figure that links to its env's page (a flex row of figures, custom.css).
        out += [":::{container} env-gallery", ""]
        for env_id in shown:
            out += [f"```{{figure}} environments/{env_id}.gif", f":alt: {GIF_POLICY} tracking {env_id}",
                    ":width: 224px", f":target: environments/{env_id}.html", "",
                    f"[{env_id}](environments/{env_id}.md)", "```", ""]
        out += [":::", ""]
    rows = [[f"[{env_id}](environments/{env_id}.md)", doc_sections(ENV_CLASSES[env_id].__doc__)[0]]
            for env_id in env_ids]
    toctree = ["```{toctree}", ":hidden:", ""] + [f"environments/{env_id}" for env_id in env_ids] + ["```"]
    return "\n".join([*out, table(["Id", "Task"], rows), "", *toctree, ""])


# ------------------------------------------------------------------------------------------------ robots


def robots_fragment() -> str:
    """Every model of ``ROBOTS``: DH table, limits, masses, home pose, workspace."""
    from ur3_gym.robots import ROBOTS

    out = [table(["Model", "`robot=`", "Reach |a2| + |a3| [m]", "Payload-free mass [kg]", "URDF"],
                 [[spec.name, f'`"{key}"`', fmt(spec.reach), fmt(sum(spec.masses) + spec.base_mass, 4),
                   f"`assets/{spec.urdf_name}`"] for key, spec in ROBOTS.items()], breakable=True), ""]
    for key, spec in ROBOTS.items():
        dh = spec.dh
        rows = []
        for i in range(6):
            rows.append([i + 1, fmt(dh.d[i]), fmt(dh.a[i]), fmt(dh.alpha[i]), fmt(dh.offset[i]),
                         f"[{fmt(math.degrees(spec.q_min[i]), 4)}, {fmt(math.degrees(spec.q_max[i]), 4)}]",
                         fmt(spec.qd_max[i], 4), fmt(spec.effort[i], 4), fmt(spec.masses[i], 4),
                         fmt(math.degrees(spec.home_q[i]), 4)])
        ws = spec.workspace
        out += [f"## {spec.name}", "",
                f'`robot="{key}"`; reach {fmt(spec.reach)} m; base mass {fmt(spec.base_mass, 4)} kg; random '
                f"references drawn in the cylinder shell of radius {fmt(ws.radius[0], 3)}-{fmt(ws.radius[1], 3)} m "
                f"and height {fmt(ws.height[0], 3)}-{fmt(ws.height[1], 3)} m; URDF `assets/{spec.urdf_name}`.", "",
                table(["Joint", "d [m]", "a [m]", "alpha [rad]", "offset [rad]", "limits [deg]", "speed [rad/s]",
                       "effort [Nm]", "link mass [kg]", "home [deg]"], rows, breakable=True), ""]
    return "\n".join(out)


# ------------------------------------------------------------------------------------------------ controllers


def _step_costs(leaderboard: pathlib.Path) -> dict[str, list[tuple[str, str, str, float, str]]]:
    """The leaderboard's controllers' test-suite entries by name: [(env id, backend, track, step time [s], spec)]."""
    if not leaderboard.exists():
        return {}
    rows = [e for e in json.loads(leaderboard.read_text()).get("entries", []) if e["suite"] == "test"]
    out: dict[str, list] = {}
    for row in rows:
        if row.get("kind") != "classical" or row.get("mean_step_time_s") is None:
            continue
        name = str(row["policy"]).split(":", 1)[0]
        out.setdefault(name, []).append((row["env_id"], row["sim"], row["track"], float(row["mean_step_time_s"]),
                                         str(row["policy"])))
    return out


def controllers_fragment(leaderboard: pathlib.Path) -> str:
    """Every registered controller: class, law, arguments, what it reads, compute per step."""
    from ur3_gym import controllers
    from ur3_gym.robots import UR3_SPEC

    costs = _step_costs(leaderboard)
    classes = {name: type(entry.factory(UR3_SPEC, 0.04)) for name, entry in controllers.BUILTIN_CONTROLLERS.items()}
    out = [table(["Spec", "Class", "Arguments (defaults)"],
                   [[f"[`{name}`](#{name})", f"`{classes[name].__name__}`",
                     ", ".join(f"`{k}={v:g}`" for k, v in entry.defaults.items()) or "none"]
                    for name, entry in controllers.BUILTIN_CONTROLLERS.items()], breakable=True), ""]
    for name, entry in controllers.BUILTIN_CONTROLLERS.items():
        cls = classes[name]
        doc = inspect.getdoc(cls) or ""
        args = google_section(cls.__doc__, "Args")
        spec = name + (":" + ",".join(f"{k}={v:g}" for k, v in entry.defaults.items()) if entry.defaults else "")
        out += [f"({name})=", f"## `{name}`", "",
                f"`{cls.__module__}.{cls.__name__}`: {doc.splitlines()[0] if doc else ''}", ""]
        if name in LAWS:
            out += ["$$", LAWS[name], "$$", "", LAW_NOTES.get(name, ""), ""]
        body = first_paragraph(cls.__doc__)
        if body:
            out += [body, ""]
        arg_rows = [[f"`{k}`", f"`{v:g}`", args.get(k, "")] for k, v in entry.defaults.items()]
        if arg_rows:
            out += ["Spec arguments (`--policy " + spec + "`):", "",
                    table(["Argument", "Default", "Meaning"], arg_rows, breakable=True), ""]
        else:
            out += [f"Spec: `--policy {name}` (no arguments).", ""]
        rows = sorted(costs.get(name, []), key=lambda r: (r[2], r[1], r[0]))
        if rows:
            out += ["Compute per control step, policy only, on the leaderboard's test suites "
                    "(`baselines/results/leaderboard/leaderboard.json`, the mean over the suite's steps):", "",
                    table(["Task", "Backend", "Track", "Spec", "Step [us]"],
                          [[r[0], r[1], r[2], f"`{r[4]}`", f"{r[3] * 1e6:.0f}"] for r in rows], breakable=True), ""]
        else:
            out += ["(No leaderboard row scores it yet: `python benchmarks/bench_controllers.py` measures its "
                    "compute per step.)", ""]
    return "\n".join(out)


# ------------------------------------------------------------------------------------------------ realism


def design_realism_sources(design: pathlib.Path) -> dict[str, tuple[str, str]]:
    """The realism sources: field -> (typical figure, source), from the table of ``docs/design.md``."""
    text = design.read_text()
    start = text.find("## `ur3_gym.realism`")
    out: dict[str, tuple[str, str]] = {}
    if start < 0:
        return out
    for line in text[start:].splitlines()[1:]:
        if line.startswith("## "):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")] if line.startswith("|") else []
        if len(cells) == 3 and cells[0].startswith("`"):
            out[cells[0].strip("`")] = (cells[1], cells[2])
    return out


def unit_of(text: str) -> str:
    """The unit of a field from its description: its bracketed units (``[m, m, rad, rad]``, ``[s]``)."""
    found = [u for u in re.findall(r"\[([^\]]*)\]", text) if not re.match(r"^\d|.*jitter", u)]
    if not found:
        return "-"
    if "(" in found[0]:
        return found[0]
    return ", ".join(dict.fromkeys(found))


def realism_fragment(design: pathlib.Path) -> str:
    """Every field of ``Realism``: unit, default (off), the ``"typical"`` preset's value and its source."""
    from ur3_gym import realism

    attributes = google_section(realism.Realism.__doc__, "Attributes")
    sources = design_realism_sources(design)
    typical = realism.PRESETS["typical"]
    rows = []
    for field in dataclasses.fields(realism.Realism):
        if field.name == "preset":
            continue
        text = attributes.get(field.name, "")
        default = field.default if field.default is not dataclasses.MISSING else field.default_factory()
        value = getattr(typical, field.name)
        figure, source = sources.get(field.name, ("", ""))
        rows.append([f"`{field.name}`", unit_of(text), f"`{default!r}`",
                     (figure or f"`{value!r}`") if value != default else "off",
                     source or ("-" if value == default else ""), text])
    return table(["Field", "Unit", "Default (off)", "`typical`", "Source of the typical figure", "What it is"],
                 rows, breakable=True) + "\n"


# ------------------------------------------------------------------------------------------------ results


def results_pages(results: pathlib.Path, docs: pathlib.Path) -> list[pathlib.Path]:
    """The results pages (``results/*.md``, their CSVs), the interactive board and the agents' cards; the pages.

    ``results_pages.write_pages``, ``board_pages.write_board`` and ``card_pages.write_cards``: the tables' agents
    and the board's rows link to the cards.
    """
    cards = _script("card_pages")
    stored = cards.ac.collect()
    pages = _results_module().write_pages(results, docs, write, cards.table_link(stored))
    pages += _script("board_pages").write_board(docs, write)
    return pages + cards.write_cards(docs, write, stored)


def _script(name: str):
    """A module of ``docs/_scripts``, imported from beside this file (run as a script, from conf.py or a test)."""
    import importlib

    here = str(pathlib.Path(__file__).resolve().parent)
    if here not in sys.path:
        sys.path.insert(0, here)
    return importlib.import_module(name)


def _results_module():
    return _script("results_pages")


def headline_table(leaderboard: pathlib.Path, breakable: bool = False) -> str:
    """The leaderboard's headline table: every policy's median RMS position error and success on each task.

    ``ur3_gym.leaderboard.headline_table``'s (the ideal track on the kinematic backend: the classical controllers,
    then each learned agent and imitation student as the seed chosen on validation), which
    ``baselines/leaderboard.py --render`` writes into README.md (``tests/test_docs.py`` compares the two).
    """
    from ur3_gym.leaderboard import headline_table as rows_of

    return table(*rows_of(json.loads(leaderboard.read_text())), breakable=breakable)


# ------------------------------------------------------------------------------------------------ API


def public_modules() -> list[str]:
    """Every module of the package whose name has no leading underscore, in import-path order."""
    import pkgutil

    import ur3_gym

    names = ["ur3_gym"]
    for info in pkgutil.walk_packages(ur3_gym.__path__, "ur3_gym."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def api_pages(out: pathlib.Path) -> None:
    """``api/index.md`` and one page per top-level unit of the package (``api/<unit>.md``), by autodoc."""
    from ur3_gym.env.single import ENV_CLASSES

    generated = sorted(cls.__name__ for cls in ENV_CLASSES.values())
    vector = sorted(name.replace("Env", "VectorEnv") for name in generated)
    exclude = {"ur3_gym.env.single": generated, "ur3_gym.env.vector": vector}
    units: dict[str, list[str]] = {}
    for name in public_modules():
        unit = ".".join(name.split(".")[:2])
        units.setdefault(unit, []).append(name)
    for unit, modules in units.items():
        lines = [f"# `{unit}`", ""]
        if unit == "ur3_gym.env":
            lines += ["The generated env classes (one per task) are documented on their pages: "
                      "[Environments](../environments.md).", ""]
        for module in modules:
            # Only what the module defines (a package's __all__ re-exports its submodules' names, which their
            # own pages document).
            lines += ["```{eval-rst}", f".. automodule:: {module}", "   :ignore-module-all:"]
            if module in exclude:
                lines.append(f"   :exclude-members: {', '.join(exclude[module])}")
            lines += ["```", ""]
        write(out / f"{unit}.md", "\n".join(lines))
    index = ["# API reference", "",
             "Every public module of the package, from its docstrings (autodoc, Google style). How the parts fit "
             "together, and why: [Design](../design.md).", "",
             "```{toctree}", ":maxdepth: 1", "", *units, "```", ""]
    write(out / "index.md", "\n".join(index))


# ------------------------------------------------------------------------------------------------ all


def generate(docs: pathlib.Path = DOCS, gifs: bool = True, design: pathlib.Path | None = None,
             results: pathlib.Path | None = None) -> list[pathlib.Path]:
    """Write every generated page under ``docs`` (``environments/`` and ``_generated/``); the env pages' paths.

    Args:
        docs: The documentation's source folder.
        gifs: Render each env's GIF if it is not there yet (``UR3_GYM_DOCS_GIFS=0`` turns it off too).
        design: ``docs/design.md`` (the realism sources' table); default the project's.
        results: ``baselines/RESULTS.md``; default the project's.

    Returns:
        The env pages written.
    """
    import ur3_gym

    design = design or DOCS / "design.md"
    results = results or ROOT / "baselines" / "RESULTS.md"
    gifs = gifs and os.environ.get("UR3_GYM_DOCS_GIFS", "1") != "0"
    env_dir, gen = docs / "environments", docs / "_generated"
    pages = []
    for env_id in ur3_gym.ENV_IDS:
        gif = env_dir / f"{env_id}.gif"
        if gifs and not gif.exists():
            render_gif(env_id, gif)
        page = env_dir / f"{env_id}.md"
        write(page, env_page(env_id, gif.name if gif.exists() else None))
        pages.append(page)
    write(gen / "environments.md", env_index(ur3_gym.ENV_IDS, {env_id: (env_dir / f"{env_id}.gif").exists()
                                                               for env_id in ur3_gym.ENV_IDS}))
    write(gen / "robots.md", robots_fragment())
    write(gen / "controllers.md", controllers_fragment(ROOT / "baselines" / "results" / "leaderboard" /
                                                       "leaderboard.json"))
    write(gen / "realism.md", realism_fragment(design))
    results_pages(results, docs)
    leaderboard = ROOT / "baselines" / "results" / "leaderboard" / "leaderboard.json"
    if leaderboard.exists():
        write(gen / "headline.md", headline_table(leaderboard, breakable=True) + "\n")
    api_pages(docs / "api")
    return pages


def main(argv=None) -> int:
    """Command line: write the pages, or (``--readme-gif``) the README's GIF of the figure-eight."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", type=pathlib.Path, default=DOCS, help="the documentation's source folder")
    parser.add_argument("--no-gifs", action="store_true", help="do not render the env pages' GIFs")
    parser.add_argument("--force-gifs", action="store_true", help="render the GIFs again")
    parser.add_argument("--readme-gif", type=pathlib.Path, help="write the README's GIF there, then stop")
    args = parser.parse_args(argv)
    if args.readme_gif:
        print(render_gif("UR3FigureEightTracking-v0", args.readme_gif))
        return 0
    if args.force_gifs:
        for gif in (args.docs / "environments").glob("*.gif"):
            gif.unlink()
    for page in generate(args.docs, gifs=not args.no_gifs):
        print(page)
    write_observation_table(args.docs / "environments.md")
    print(args.docs / "environments.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
