"""The probe sweep's summary table, per scene over its seeds, against ours (tiles, +-1.0 m).

cd docs/results/table1/iiwa_vision && python probe_summary.py probe_*.csv
"""

import sys

import pandas as pd

rows = pd.concat([pd.read_csv(path) for path in sys.argv[1:]])
rows["scene"] = (
    rows["scene_sdfs"].str.removesuffix(".sdf") + " +-" + rows["camera.view_half_width"].astype(str)
)
ours = rows[rows["scene"] == "floor_tiles_wide +-1.0"].set_index("seed")["held_out_mse"]
rings = [c for c in rows.columns if c.startswith("ring")]
table = []
for scene, group in rows.groupby("scene", sort=False):
    group = group.set_index("seed")
    mse = group["held_out_mse"]
    row = {
        "scene": scene,
        "seeds": len(group),
        "held-out MSE": f"{mse.mean():.3f} +- {mse.std(ddof=1):.3f}",
        "against ours": f"{mse.mean() / ours.mean() - 1:+.0%}, lower on "
        f"{int((mse < ours).sum())} of {len(ours)}",
        "not learned": int((mse >= group["zero_mse"]).sum()),
        "error (m)": f"{group['error_m'].mean():.3f}",
    }
    for ring in rings:
        row[ring.removeprefix("ring").removesuffix("_m")] = f"{group[ring].mean():.3f}"
    for name in ("outer_x_m", "outer_y_m", "border_m"):
        row[name.removesuffix("_m")] = f"{group[name].mean():.3f}"
    table.append(row)
print(pd.DataFrame(table).to_markdown(index=False))
