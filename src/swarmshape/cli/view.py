"""``swarmshape view``, ``animate`` and ``formations``: a run in 3-D in a browser, as a video, the templates."""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["add_parsers", "view", "animate", "formations"]


def add_parsers(sub) -> None:
    forms = sub.add_parser("formations", help="draw every formation template to a PNG")
    forms.add_argument("--out", type=Path, default=Path("runs/formations.png"))
    forms.add_argument("--slots", type=int, default=119)
    forms.set_defaults(handler=formations)
    view_parser = sub.add_parser("view", help="write RUN_DIR/viewer.html: the run in 3-D in any browser, offline")
    view_parser.add_argument("run_dir", type=Path, help="a run's output folder")
    view_parser.add_argument("--out", type=Path, default=None, help="where to write the page (default RUN_DIR/viewer.html)")
    view_parser.add_argument("--open", action="store_true", help="open it in the default browser")
    view_parser.set_defaults(handler=view)
    animate_parser = sub.add_parser("animate", help="the run as a video: 3-D view, XOY and XOZ planes (.mp4 or .gif)")
    animate_parser.add_argument("run_dir", type=Path)
    animate_parser.add_argument("--out", type=Path, required=True, help="run.mp4 or run.gif")
    animate_parser.add_argument("--fps", type=float, default=20.0, help="video frames per second (default 20)")
    animate_parser.add_argument("--speed", type=float, default=1.0, help="simulated seconds per video second (default 1)")
    animate_parser.add_argument("--quiet", action="store_true", help="no progress bar")
    animate_parser.set_defaults(handler=animate)


def formations(args) -> int:
    from swarmshape import model
    from swarmshape.viz import plot_formations, save_figure

    if args.slots < 1:
        print("swarmshape: --slots: must be >= 1", file=sys.stderr)
        return 2
    n = args.slots
    templates = [model.v_formation(n), model.circle_formation(n), model.lines_formation(n), model.grid_formation(n),
                 model.sphere_formation(n)]
    save_figure(plot_formations(templates), args.out)
    print(f"wrote {args.out}")
    return 0


def animate(args) -> int:
    from swarmshape.io import RunReadError
    from swarmshape.viz import AnimationError, animate as animate_run

    try:
        path = animate_run(args.run_dir, args.out, fps=args.fps, speed=args.speed, progress=not args.quiet)
    except (AnimationError, RunReadError) as error:
        print(f"swarmshape: animate: {error}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


def view(args) -> int:
    from swarmshape.io import RunReadError
    from swarmshape.viz import write_viewer

    try:
        page = write_viewer(args.run_dir, args.out)
    except RunReadError as error:
        print(f"swarmshape: view: {error}", file=sys.stderr)
        return 2
    print(f"wrote {page} ({page.stat().st_size / 1e6:.1f} MB)")
    if args.open:
        import webbrowser

        webbrowser.open(page.resolve().as_uri())
    return 0
