"""`modpack sim snapshot`: one frame of each camera of a simulated task scene, as PNG files."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from modpack.cli.common import OVERRIDES_HELP, console, fail, load_config


def register(app: typer.Typer) -> None:
    sim_app = typer.Typer(help="The MuJoCo simulation: look at a task's scene.", no_args_is_help=True)

    @sim_app.command("snapshot")
    def snapshot(
        overrides: Optional[List[str]] = typer.Argument(None, help=OVERRIDES_HELP),
        out: Path = typer.Option(Path("."), "--out", help="Folder the PNG files are written to."),
        seed: int = typer.Option(0, "--seed", min=0, help="Episode seed: the task's reset(seed) places the objects."),
        look_down: float = typer.Option(0.0, "--look-down", min=0.0, max=1.2,
                                        help="rad the head pitches down from its home pose (its last pitch joint)."),
    ) -> None:
        """Render every camera of `robot` in `task`'s scene at episode `seed`, robot at home.

        Example: modpack sim snapshot robot=arx5 task=cloth --look-down 0.6 --out docs/images"""
        from PIL import Image

        from modpack.sim.physics.snapshot import snapshot as take

        cfg = load_config(overrides)
        try:
            frames = take(cfg, seed=seed, look_down=look_down)
        except (ValueError, RuntimeError) as err:
            raise fail(f"sim snapshot: {err}", code=1) from None
        out.mkdir(parents=True, exist_ok=True)
        for name, image in frames.items():
            path = out / f"{cfg.robot.name}_{cfg.task.name if cfg.task else 'empty'}_{name}.png"
            Image.fromarray(image).save(path)
            console.print(f"wrote {path}")

    app.add_typer(sim_app, name="sim")
