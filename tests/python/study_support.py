"""Test doubles for the study tests: a trial back-end that writes the contract files of a trial
(telemetry.arrows, events.jsonl, trial.json; HELPERS.md "Telemetry of a trial") from a seeded
random process, and a participant sampler. They stand in for rgc.sim so that the runner and the
analysis can be tested on their own; the end-to-end tests use the real simulator."""
from __future__ import annotations

import json
import os
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.ipc as ipc

VEC = ("x", "xd", "x_ref", "xd_ref", "e", "ed", "F_h", "U_p", "U_v", "xd_cmd")


def synthetic_participants(n, seed, population=None):
    rng = np.random.default_rng(seed)
    return [{"tempo": float(rng.uniform(0.8, 1.2)), "bias": float(rng.normal(0, 0.01))} for _ in range(n)]


def telemetry_frame(n: int, rng: np.random.Generator, scale: float, dt: float = 0.01) -> pd.DataFrame:
    t = np.arange(n) * dt
    cols = {"t": t}
    ref = np.stack([0.1 * np.sin(t), 0.05 * np.cos(t), 0.02 * t], axis=1)
    dref = np.stack([0.1 * np.cos(t), -0.05 * np.sin(t), 0.02 * np.ones_like(t)], axis=1)
    x = ref + scale * rng.normal(size=ref.shape)
    xd = dref + scale * rng.normal(size=ref.shape)
    vec = {"x": x, "x_ref": ref, "xd": xd, "xd_ref": dref, "e": ref - x, "ed": dref - xd,
           "F_h": rng.normal(size=ref.shape), "U_p": 50 * scale * rng.normal(size=ref.shape) + 0.5,
           "U_v": rng.normal(size=ref.shape), "xd_cmd": xd}
    for name in VEC:
        for k, a in enumerate("xyz"):
            cols[f"{name}_{a}"] = vec[name][:, k]
    for name in ("A_p", "A_v", "P_hat", "V_hat", "c_p", "c_v", "belief_00", "belief_01", "belief_10",
                 "belief_11", "s", "progress", "S", "port_energy"):
        cols[name] = rng.uniform(0, 1, n)
    cols["repetition"] = (t // 2).astype(np.int64)
    cols["outward"] = np.ones(n, dtype=bool)
    cols["speaking"] = np.zeros(n, dtype=bool)
    cols["safety_status"] = np.zeros(n, dtype=np.int64)
    return pd.DataFrame(cols)


def write_arrows(path: str, frame: pd.DataFrame, batches: int = 3) -> None:
    table = pa.Table.from_pandas(frame, preserve_index=False)
    with pa.OSFile(path, "wb") as sink, ipc.new_stream(sink, table.schema) as writer:
        for chunk in np.array_split(np.arange(len(frame)), batches):
            writer.write_table(table.slice(int(chunk[0]), len(chunk)))


def synthetic_trial(condition, P, V, seed=0, out=None, config=None):
    """Deterministic in (condition, P, V, seed); errors shrink with compliance and with 'adaptive'."""
    rng = np.random.default_rng(seed)
    scale = 0.02 * (1.5 - 0.4 * P - 0.4 * V) * (0.7 if condition.startswith("adaptive") else 1.0)
    n = 300
    frame = telemetry_frame(n, rng, scale)
    duration = float(frame["t"].iloc[-1] + 0.01)
    events = []
    if condition != "physical_only":
        for k in range(int(rng.integers(2, 6))):
            enc = rng.uniform() < 0.2 + 0.3 * V
            text = "good job" if enc else "move your arm to the left"
            events.append({"type": "utterance", "onset": 0.5 * k, "duration": 0.4, "text": text,
                           "words": len(text.split()), "category": "encouraging" if enc else "instructional"})
    if out is not None:
        write_arrows(os.path.join(out, "telemetry.arrows"), frame)
        with open(os.path.join(out, "events.jsonl"), "w") as f:
            for e in events:
                f.write(json.dumps(e) + "\n")
        with open(os.path.join(out, "trial.json"), "w") as f:
            json.dump({"condition": condition, "P": P, "V": V, "seed": seed, "backend": "synthetic",
                       "config_trial": (config or {}).get("trial")}, f)
    return SimpleNamespace(telemetry=frame, events=events, completed=True, duration=duration)


def failing_trial(condition, P, V, seed=0, out=None, config=None):
    raise RuntimeError("boom")


def config_rejecting_trial(condition, P, V, seed=0, out=None, config=None):
    import rgc

    raise rgc.ConfigError("sim.bogus: unknown key")


def mode_trial(condition, P, V, seed=0, out=None, config=None):
    """synthetic_trial whose errors are 1.5 times as large when the controller section asks for the
    prototype preset (``defaults = "prototype"``): a known difference between the two modes. The
    controller section it received is kept in trial.json."""
    prototype = ((config or {}).get("controller") or {}).get("defaults") == "prototype"
    rng = np.random.default_rng(seed)
    scale = 0.02 * (1.5 - 0.4 * P - 0.4 * V) * (1.5 if prototype else 1.0)
    frame = telemetry_frame(300, rng, scale)
    if out is not None:
        write_arrows(os.path.join(out, "telemetry.arrows"), frame)
        with open(os.path.join(out, "events.jsonl"), "w") as f:
            f.write("")
        with open(os.path.join(out, "trial.json"), "w") as f:
            json.dump({"condition": condition, "P": P, "V": V, "seed": seed, "backend": "synthetic",
                       "phase": "completed" if P else "time_limit",
                       "controller": (config or {}).get("controller")}, f)
    return SimpleNamespace(telemetry=frame, events=[], completed=bool(P), duration=3.0)
