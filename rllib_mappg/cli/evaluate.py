"""``rllib evaluate``: its arguments, the checks on what it may write, and its
summary. The evaluation itself is ``rllib_mappg.evaluation.evaluate_checkpoint``."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any, Mapping, Optional

from rllib_mappg.cli_common import CLIError, parse_json_object
from rllib_mappg.config_ranges import SEED_LIMIT, first_non_finite

#: The most episodes one ``rllib evaluate`` runs: a few zeros too many would otherwise
#: run for days in one process (100000 1000-step MaMuJoCo episodes already take hours).
MAX_EPISODES = 100_000
#: Frames are held in memory until the video is written, so the default stays short
#: (an MPE episode whole, half of a 1000-step MaMuJoCo one).
DEFAULT_VIDEO_MAX_FRAMES = 500


def add_evaluate_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds ``rllib evaluate``'s arguments; wire with ``set_defaults(func=cmd_evaluate)``."""
    parser.add_argument("checkpoint", help="Algorithm checkpoint directory, e.g. "
                        ".../<trial>/checkpoint_000000 (never written to)")
    parser.add_argument("--episodes", type=int, default=10, metavar="N",
                        help=f"Number of episodes, 1 to {MAX_EPISODES} (default 10)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--explore", dest="explore", action="store_true",
                      help="Sample actions from the policy distribution")
    mode.add_argument("--no-explore", dest="explore", action="store_false",
                      help="Greedy (deterministic) actions (the default)")
    parser.set_defaults(explore=False)
    parser.add_argument("--env-config", metavar="JSON",
                        help="JSON object merged over the checkpoint's env_config, e.g. "
                        "'{\"max_cycles\": 50}'")
    parser.add_argument("--output", metavar="FILE.json",
                        help="Write the full results (per-episode returns and lengths) as JSON")
    parser.add_argument("--force", action="store_true",
                        help="Overwrite --output / --video if they exist")
    parser.add_argument("--seed", type=int, default=0,
                        help="Episode i resets the env with seed + i; 0 <= seed < 2**32, "
                        "numpy's limit (default 0)")
    parser.add_argument("--video", metavar="FILE",
                        help="Record the first episode to FILE (.gif, or .mp4 with the "
                        "'video' extra); MaMuJoCo renders offscreen (MUJOCO_GL=egl by default "
                        "without a display)")
    parser.add_argument("--video-fps", type=float, metavar="FPS",
                        help="Video frame rate (default: the env's, at most 50)")
    parser.add_argument("--video-max-frames", type=int, default=DEFAULT_VIDEO_MAX_FRAMES,
                        metavar="N",
                        help="Most frames the video keeps, the reset's included (default "
                        f"{DEFAULT_VIDEO_MAX_FRAMES}). At the limit the video ends and "
                        "the episode runs on to its end, scored as without a video; an "
                        "episode of L steps needs L + 1 (a 1000-step Walker2d episode: 1001)")
    parser.add_argument("--trust-unverified", action="store_true",
                        help="Also load a checkpoint without rllib_mappg_manifest.json "
                        "(RLlib's own or an older version's) or one whose files no longer "
                        "match it: its pickles run code, so only one you trust")


def _is_within(path: Path, root: Path) -> bool:
    try:
        path.relative_to(root)
        return True
    except ValueError:
        return False


def summary_lines(result: Mapping[str, Any]) -> list[str]:
    """The human-readable summary ``rllib evaluate`` prints."""
    mode = "explore (sampled actions)" if result["explore"] else "greedy"
    r, n = result["team_return"], result["episode_length"]
    return [
        f"{result['algorithm']} checkpoint {result['checkpoint']}",
        f"env {result['env']} {json.dumps(result['env_config'], sort_keys=True)}",
        f"{result['episodes']} episodes, {mode}, seeds {result['seed']}.."
        f"{result['seed'] + result['episodes'] - 1}",
        f"team return     mean {r['mean']:10.3f}  std {r['std']:9.3f}  "
        f"min {r['min']:10.3f}  max {r['max']:10.3f}",
        f"episode length  mean {n['mean']:10.1f}  std {n['std']:9.1f}  "
        f"min {n['min']:10.0f}  max {n['max']:10.0f}",
    ]


def _check_output_file(flag: str, value: Optional[str], ckpt: Path, force: bool,
                       example: str) -> Optional[Path]:
    """The absolute path a file-writing flag names, or CLIError: never inside the
    checkpoint, never a directory, never over an existing file without --force."""
    if not value:
        return None
    path = Path(os.path.abspath(os.path.expanduser(value)))
    if _is_within(path, ckpt.resolve()) or _is_within(path, ckpt):
        raise CLIError(
            f"{flag} {path} lies inside the checkpoint directory {ckpt}; the "
            "evaluator never writes there. Choose a path outside it."
        )
    if path.is_dir():
        raise CLIError(f"{flag} {path} is a directory; give a file name such as {example}.")
    if path.exists() and not force:
        raise CLIError(
            f"{flag} {path} already exists and was left unchanged; pass --force "
            "to overwrite it, or choose another file."
        )
    if not path.parent.is_dir():
        raise CLIError(f"{flag} {path}: the directory {path.parent} does not exist.")
    return path


def cmd_evaluate(args: argparse.Namespace) -> int:
    """``rllib evaluate``: prints a summary, writes JSON with ``--output``. Returns 0.

    User errors raise ``rllib_mappg.cli_common.CLIError`` (exit status 2), before any
    episode runs where possible. Never writes into the checkpoint directory; an
    existing ``--output`` is kept unless ``--force`` is given.
    """
    env_config = parse_json_object(args.env_config, "--env-config", '{"max_cycles": 50}')
    found = first_non_finite(env_config, "env_config")
    if found is not None:
        raise CLIError(f"--env-config: {found[0]} is {found[1]!r}; every number in a config "
                       "must be finite.")
    if args.episodes < 1:
        raise CLIError(f"--episodes must be >= 1, got {args.episodes}.")
    if args.episodes > MAX_EPISODES:
        raise CLIError(f"--episodes must be <= {MAX_EPISODES}, got {args.episodes}; for more, "
                       f"run it again with --seed raised by {MAX_EPISODES} (episode i is "
                       "seeded with seed + i).")
    if args.seed < 0:
        raise CLIError(f"--seed must be >= 0, got {args.seed}.")
    if args.seed >= SEED_LIMIT:
        # Training's seed limit too; past 2**64 torch.manual_seed failed once the checkpoint
        # had loaded, with "Overflow when unpacking long long", naming no flag.
        raise CLIError(f"--seed must be < 2**32 = {SEED_LIMIT} (numpy's seed limit), "
                       f"got {args.seed}.")
    trust = bool(getattr(args, "trust_unverified", False))
    from rllib_mappg.checkpoints import read_checkpoint
    from rllib_mappg.evaluation import evaluate_checkpoint

    try:
        ckpt = read_checkpoint(args.checkpoint, trust)[0]
    except (FileNotFoundError, ValueError) as e:
        raise CLIError(str(e))

    force = bool(getattr(args, "force", False))
    output = _check_output_file("--output", args.output, ckpt, force, "eval.json")
    video = _check_output_file("--video", getattr(args, "video", None), ckpt, force, "episode.gif")
    if getattr(args, "video_fps", None) is not None and args.video_fps <= 0:
        raise CLIError(f"--video-fps must be > 0, got {args.video_fps}.")
    max_frames = getattr(args, "video_max_frames", DEFAULT_VIDEO_MAX_FRAMES)
    if max_frames < 1:
        raise CLIError(f"--video-max-frames must be >= 1, got {max_frames}.")

    try:
        result = evaluate_checkpoint(
            ckpt, episodes=args.episodes, explore=args.explore,
            env_config=env_config or None, seed=args.seed, trust_unverified=trust,
            video=video, video_fps=getattr(args, "video_fps", None),
            video_max_frames=max_frames,
        )
    except (FileNotFoundError, ValueError) as e:
        hint = ""
        if env_config:
            hint = (f" (--env-config {json.dumps(env_config)} was merged over the "
                    "checkpoint's env_config: fix or drop it.)")
        raise CLIError(f"{e}{hint}")

    for line in summary_lines(result):
        print(line, flush=True)
    if video is not None:
        frames, steps = result["video_frames"], result["lengths"][0]
        cut = (f"; the episode ran {steps} steps, the video stops at --video-max-frames "
               f"{max_frames}" if frames < steps + 1 else "")
        print(f"Wrote {video} ({frames} frames{cut})", flush=True)
    if output is not None:
        tmp = output.with_name(f".{output.name}.tmp{os.getpid()}")
        try:
            tmp.write_text(json.dumps(result, indent=2) + "\n")
            os.replace(tmp, output)
        except OSError as e:
            tmp.unlink(missing_ok=True)
            raise CLIError(f"Cannot write --output {output}: {e.strerror or e}")
        print(f"Wrote {output}", flush=True)
    return 0
