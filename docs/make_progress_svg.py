"""Write docs/images/progress.svg: what ``rbil run sapientino`` shows on a terminal (its
progress bars, notes and summary as they stand at the end of the run).

Run from the repository root: ``python docs/make_progress_svg.py [--quick]`` (the whole run:
a few minutes on 2 CPU cores).
"""

from __future__ import annotations

import io
import os
import sys
import tempfile

from rich.console import Console

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from rbil_jax.pipeline import imitate  # noqa: E402
from rbil_jax.pipeline.display import Bars  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "images", "progress.svg")


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    # a console that records; off a terminal the bars are drawn once, as they end
    console = Console(record=True, file=io.StringIO(), width=112, color_system="truecolor")
    with tempfile.TemporaryDirectory() as tmp:
        imitate("sapientino", {"quick": quick}, out_dir=os.path.join(tmp, "run"),
                progress=Bars(console), artifacts=False)
    console.save_svg(OUT, title="rbil run sapientino" + " --quick" * quick)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
