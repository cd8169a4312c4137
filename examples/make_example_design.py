"""Write examples/example_design.json (a known path design and six of its points, in millimetres) and
examples/points.csv (those six points, the input of the README's designer session).

Not a synthesis result: the design is constructed (the README's path tour), so its fit is round-off.
It exists so that `ocon show` and `ocon export` have a shipped input; regenerate with
`python examples/make_example_design.py`.
"""

from pathlib import Path

import numpy as np

from ocon_env import design_file
from ocon_env.path import Design, fit, rotation_matrix

design = Design(
    a12=0.3,
    alpha12=np.radians(20.0),
    scale=120.0,
    point=[-0.2, 0.3, 0.1],
    rotation=rotation_matrix([0.2, -0.3, 0.4]),
    translation=[50.0, 0.0, 10.0],
)
waypoints = design.trace(np.radians([0.0, 50.0, 120.0, 190.0, 250.0, 310.0]))
scored = fit(design, waypoints)
out = Path(__file__).resolve().parent / "example_design.json"
design_file.write(
    out,
    design_file.DesignFile(
        design=design,
        task="path",
        waypoints=waypoints,
        theta=np.asarray(scored.theta).reshape(-1),
        fit=float(np.asarray(scored.fit).reshape(-1)[0]),
        method="constructed (known design, examples/make_example_design.py)",
        units="mm",
    ),
)
csv = out.parent / "points.csv"
csv.write_text("x_mm,y_mm,z_mm\n" + "".join(f"{x:.6f},{y:.6f},{z:.6f}\n" for x, y, z in waypoints))
print(f"wrote {out} and {csv}")
