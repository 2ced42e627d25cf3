"""The CSV files of one simulated run (``dess simulate --out``): trajectories at every
integration step (with a storage device that has states: its delivered power ``P_s_<bus>_pu``,
the mean over the step ending at the row, and state of charge ``soc_<bus>``, empty when unlimited), the storage setpoints per control step, and the detailed model's field,
terminal voltage and mechanical power when it ran."""
from __future__ import annotations

import csv
import io
from pathlib import Path

from dess.config.files import atomic_write_text


def csv_text(header, rows) -> str:
    """CSV text. ``rows``: a list of rows, or a list of column blocks (2-D arrays of equal
    length, side by side) turned into rows in chunks."""
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(header)
    if rows and hasattr(rows[0], "ndim"):
        import numpy as np
        n = len(rows[0])
        for a in range(0, n, 20_000):
            w.writerows(np.hstack([b[a:a + 20_000] for b in rows]).tolist())
    else:
        w.writerows(rows)
    return buf.getvalue()


def write_csv(path: Path, header, rows) -> Path:
    return atomic_write_text(path, csv_text(header, rows))


def write_trajectories(res, out: Path) -> None:
    """trajectories.csv, setpoints.csv (and detailed.csv for the detailed model) of ``res`` in ``out``."""
    import numpy as np
    out = Path(out)
    buses = [int(b) for b in res.gen_buses]
    assert res.delta.shape[1] == len(buses)
    header = ["t_s"] + [f"delta_{b}_rad" for b in buses] + [f"d_omega_{b}_rad_s" for b in buses] + \
             [f"P_e_{b}_pu" for b in buses]
    cols = [res.t[:, None], res.delta, res.d_omega, res.P_e]
    if getattr(res, "P_out", None) is not None:      # a storage device with states (plant_server.storage)
        header += [f"P_s_{b}_pu" for b in buses] + [f"soc_{b}" for b in buses]
        cols += [res.P_out, res.soc]
    write_csv(out / "trajectories.csv", header, cols)
    write_csv(out / "setpoints.csv", ["k", "t_s"] + [f"P_s_{b}_pu" for b in buses],
              np.hstack([np.arange(len(res.t_k))[:, None], res.t_k[:, None], res.P_s]).tolist())
    det = getattr(res, "detail", None)
    if det is not None:
        cols = [("E_fd", "E_fd"), ("V_t", "V_t"), ("V_s", "V_s"), ("P_m", "P_m")]
        header = ["t_s"] + [f"{name}_{b}_pu" for name, _ in cols for b in buses]
        write_csv(out / "detailed.csv", header, [res.t[:, None]] + [det[k] for _, k in cols])
