"""Options and helpers shared by the CLI commands."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from wbr.io.bvh import UNIT_SCALES
from wbr.io.keypoints import LAYOUT_NAMES
from wbr.io.presets import PRESET_NAMES
from wbr.io.writers import FORMAT_SUFFIXES
from wbr.priors.registry import DEFAULT_PRIOR, PRIOR_NAMES
from wbr.refine.config import DEFAULT_METHOD as DEFAULT_REFINE
from wbr.refine.config import METHODS as REFINE_METHODS
from wbr.solve.config import BALANCE_MODES, DEFAULT_BALANCE
from wbr.types import HumanClip


def input_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Importer options for AMASS/SMPL parameter files and keypoint files (wbr.io.load.InputOptions)."""
    f = click.option(
        "--body-model",
        "body_model",
        default=None,
        type=click.Path(file_okay=False, path_type=str),
        help="Body-model directory for AMASS/SMPL files (smplx layout: DIR/smplh/SMPLH_MALE.npz, "
        "DIR/smplx/SMPLX_NEUTRAL.npz ...); default $WBR_BODY_MODELS.",
    )(f)
    f = click.option(
        "--gender",
        type=click.Choice(["neutral", "male", "female"]),
        default=None,
        help="Body model gender (default: the AMASS file's).",
    )(f)
    f = click.option(
        "--up",
        "up_axis",
        type=click.Choice(["z", "y", "y-down"]),
        default=None,
        help="Axis convention of an AMASS/SMPL or keypoint file: z (z up: AMASS, Human3.6M world), "
        "y (y up, OpenGL), y-down (camera: x right, y down, z forward). Default: z for AMASS/SMPL, "
        "y-down for COCO-17 and Human3.6M-17 keypoints.",
    )(f)
    f = click.option(
        "--min-confidence",
        "min_confidence",
        type=click.FloatRange(min=0.0),
        default=0.3,
        show_default=True,
        help="Keypoint samples with a lower confidence are filled over time (linear between confident frames).",
    )(f)
    return f


def input_options_from(kw: dict[str, Any]) -> Any:
    """The ``InputOptions`` of the ``input_options`` values in ``kw``."""
    from wbr.io.load import InputOptions

    return InputOptions(
        body_model=kw.get("body_model"),
        gender=kw.get("gender"),
        up=kw.get("up_axis"),
        min_confidence=float(kw.get("min_confidence", 0.3)),
    )


_UNITS_HELP = (
    "Length unit of the file: auto (detected from the body height; the default), "
    + ", ".join(f"{name} ({scale:g} m)" for name, scale in UNIT_SCALES.items())
    + ", or metres per file unit as a number. cmu is the CMU ASF unit; daz-scaled the DAZ figure / 128. "
    "npz, AMASS/SMPL and keypoint files are in metres: only an explicit unit rescales them."
)


def importer_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """How a human clip file is read (``wbr.io.load.import_clip``'s arguments): skeleton, units,
    frame rate, calibration frames, and ``input_options``; the same for every command that reads one."""
    f = input_options(f)
    f = click.option(
        "--skeleton",
        type=click.Choice(PRESET_NAMES + LAYOUT_NAMES, case_sensitive=False),
        default=None,
        help="Skeleton preset of the input, or keypoint layout of a keypoint file; detected from the "
        "joint names (joint count for keypoints) when omitted.",
    )(f)
    f = click.option("--units", default=None, help=_UNITS_HELP)(f)
    f = click.option(
        "--fps",
        "clip_fps",
        type=float,
        default=None,
        help="Frame rate override (file headers can be wrong; never guessed).",
    )(f)
    f = click.option(
        "--keep-tpose",
        is_flag=True,
        help="Keep a BVH's leading calibration frame(s) (T-pose, zero frame, root-reset frame).",
    )(f)
    return f


def importer_arguments(kw: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments of ``wbr.io.load.import_clip`` / ``load_clip`` from the
    ``importer_options`` values in ``kw``."""
    return {
        "skeleton": kw.get("skeleton"),
        "units": kw.get("units"),
        "fps": kw.get("clip_fps"),
        "keep_tpose": bool(kw.get("keep_tpose", False)),
        "inputs": input_options_from(kw),
    }


def clip_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Importer options for commands that solve a human clip: ``importer_options`` and ``--resample``."""
    f = importer_options(f)
    f = click.option(
        "--resample",
        type=float,
        default=None,
        help="Resample the clip to this frame rate before solving (e.g. 30 for 120 fps mocap).",
    )(f)
    return f


#: Output formats ``wbr solve`` and ``wbr batch`` write (``wbr.io.writers`` is their registry).
OUTPUT_FORMATS = tuple(FORMAT_SUFFIXES)


def solve_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """How a clip is solved and written: the options ``wbr solve`` and ``wbr batch`` share.

    The prior, its checkpoint, the balance mode, the refinement, the preview rate, the output
    format and the importer options of ``clip_options``; both commands take them under the same
    names, so a batch solves each clip exactly as ``wbr solve`` would.
    """
    decorators = (
        click.option(
            "--prior",
            type=click.Choice(PRIOR_NAMES),
            default=DEFAULT_PRIOR,
            show_default=True,
            help="How human motion becomes keypoint targets.",
        ),
        click.option("--model", "model_path", default=None, help="Learned-prior checkpoint directory (with --prior learned)."),
        click.option(
            "--balance",
            type=click.Choice(BALANCE_MODES),
            default=DEFAULT_BALANCE,
            show_default=True,
            help="static: the CoM over the support polygon while a foot is down (hard; walks lurch at the "
            "foot switch). zmp: the CoM follows a whole-clip plan whose zero-moment point stays over the "
            "planned support and that flies ballistically (smooth walks, runs and jumps). centroidal: as zmp, "
            "then planned again on the support the robot has (landings down before the other foot lifts, "
            "the CoM's height and the limbs' momentum in the plan) and solved again on that plan "
            "(dynamically consistent walks; about twice zmp's time). off: no balance.",
        ),
        click.option(
            "--refine",
            type=click.Choice(REFINE_METHODS),
            default=DEFAULT_REFINE,
            show_default=True,
            help="Whole-clip refinement after the per-frame QP: sqp smooths the motion under the same hard "
            "limits plus acceleration limits (jerk 0.02-0.5x per-frame); none is the per-frame solution, "
            "fastest; nlp is exact and slow (casadi/IPOPT).",
        ),
        click.option(
            "--max-rate",
            "max_rate",
            type=click.FloatRange(min=0.0),
            default=0.0,
            show_default=True,
            help="Preview: solve at most this many frames per second and interpolate to the clip's rate "
            "(about 4x faster on 120 fps mocap). The interpolated frames keep the joint limits, not the "
            "other constraints (feet slip, bodies dip into the ground). 0: every frame (feasible).",
        ),
        click.option(
            "--format",
            "fmt",
            type=click.Choice(OUTPUT_FORMATS),
            default="npz",
            show_default=True,
            help="npz: wbr's trajectory (root_quat_xyzw, dof_pos, targets ...). csv: the same with a header. "
            "csv-unitree: headerless root xyz, quaternion xyzw, joints in the vendor order (the G1's 36 "
            "columns of the Unitree LAFAN1 release; BeyondMimic, unitree_rl_lab, mjlab), column names in "
            "<file>.joints.txt. npz-motion: fps, joint/body names, joint_pos/vel, body_pos_w, body_quat_w "
            "(wxyz), body_lin_vel_w, body_ang_vel_w from forward kinematics.",
        ),
        click.option(
            "--output-fps",
            "output_fps",
            type=click.FloatRange(min=0.0, min_open=True),
            default=None,
            help="Resample the written trajectory to this rate (root position and joints linear, root "
            "orientation slerp), e.g. 50 for BeyondMimic; velocity limits are re-checked (a warning names "
            "the joints and frames over them). The ground and contacts are not re-solved: --resample "
            "solves at the new rate instead.",
        ),
        click.option(
            "--config",
            "config_path",
            type=click.Path(exists=True, dir_okay=False, path_type=Path),
            default=None,
            help="Per-frame solver configuration (TOML, wbr.solve.config.SolverConfig; missing keys keep their "
            "defaults; an explicit --balance overrides its balance). The configuration used is recorded in the "
            "output npz (config_toml).",
        ),
        clip_options,
    )
    for decorator in reversed(decorators):
        f = decorator(f)
    return f


def solver_config_from_options(balance: str, config_path: Path | None) -> Any:
    """The ``SolverConfig`` of ``--balance`` and ``--config``: the file's, with ``--balance`` applied
    when it was given explicitly (or the defaults with ``--balance`` when there is no file).

    Raises:
        click.BadParameter: the file is not a valid configuration (the message names the key).
    """
    import dataclasses

    from wbr.config import ConfigError, from_toml
    from wbr.solve.config import SolverConfig

    if config_path is None:
        return SolverConfig(balance=balance)
    try:
        cfg = from_toml(SolverConfig, Path(config_path).read_text(), str(config_path))
    except ConfigError as e:
        raise click.BadParameter(str(e), param_hint="--config") from e
    # Component names are known only once every component module has registered itself.
    from wbr.solve.constraints import registry

    unknown = [n for n in cfg.extra_components if n not in registry.names()]
    if unknown:
        raise click.BadParameter(f"{config_path}: extra_components: unknown component(s) {', '.join(map(repr, unknown))}; "
                                 f"expected names from {registry.names()}", param_hint="--config")
    if click.get_current_context().get_parameter_source("balance") != click.core.ParameterSource.DEFAULT:
        cfg = dataclasses.replace(cfg, balance=balance)
    return cfg


def load_clip_from_options(path: Path, kw: dict[str, Any]) -> HumanClip:
    """Load a canonical clip with the importer options of ``clip_options``."""
    from wbr.io.load import load_clip
    from wbr.io.resample import resample_clip

    clip = load_clip(path, **importer_arguments(kw))
    rate = kw.get("resample")
    return clip if rate is None else resample_clip(clip, float(rate))


@contextlib.contextmanager
def progress_bar(total: int, desc: str, disable: bool = False) -> Iterator[Any]:
    """A tqdm progress bar on stderr (``update(n)``), or a no-op when disabled."""
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit="frame", disable=disable, leave=False) as bar:
        yield bar
