"""Shared test helpers (importable because pytest puts tests/ on sys.path)."""
import numpy as np

from ins_gnss import frames


def random_rotation(rng, scale=np.pi):
    phi = rng.standard_normal(3)
    phi *= scale * rng.uniform(0.2, 1.0) / np.linalg.norm(phi)
    return frames.rotation_matrix(phi)


def solution_errors(solution, truth, after=None):
    """Errors solution - truth at the solution epochs inside the truth span (truth interpolated
    linearly; yaw unwrapped first). Returns dict with time, pos_ned (m), vel_ned (m/s),
    att (deg roll/pitch/yaw, wrapped) and the matching 1-sigma arrays, plus bias errors if the
    truth has them. Independent of ins_gnss.evaluate on purpose."""
    import pymap3d

    t = solution["time"]
    keep = (t >= truth["time"][0]) & (t <= truth["time"][-1])
    if after is not None:
        keep &= t >= after
    t = t[keep]

    def interp(key, angle=False):
        values = np.unwrap(np.radians(truth[key])) if angle else truth[key]
        out = np.interp(t, truth["time"], values)
        return np.degrees(out) if angle else out

    sol = {k: v[keep] for k, v in solution.items()}
    n, e, d = pymap3d.geodetic2ned(sol["lat"], sol["lon"], sol["height"],
                                   interp("lat"), interp("lon"), interp("height"))
    out = {"time": t, "pos_ned": np.column_stack([n, e, d]),
           "pos_std": np.column_stack([sol[f"pos_std_{a}"] for a in "ned"])}
    if "vel_n" in truth:
        out["vel_ned"] = np.column_stack([sol[f"vel_{a}"] - interp(f"vel_{a}") for a in "ned"])
        out["vel_std"] = np.column_stack([sol[f"vel_std_{a}"] for a in "ned"])
    if "roll" in truth:
        att = np.column_stack([sol[k] - interp(k, angle=True) for k in ("roll", "pitch", "yaw")])
        out["att"] = (att + 180.0) % 360.0 - 180.0
        out["att_std"] = np.column_stack([sol[f"{k}_std"] for k in ("roll", "pitch", "yaw")])
    for group in ("gyro_bias", "accel_bias"):
        if f"{group}_x" in truth:
            out[group] = np.column_stack([sol[f"{group}_{a}"] - interp(f"{group}_{a}") for a in "xyz"])
            out[f"{group}_std"] = np.column_stack([sol[f"{group}_std_{a}"] for a in "xyz"])
    return out
