"""``flutterwatch update SESSION.mcap``: the model updated from a flight's measured modes, for
the next flight's prediction.

The session goes through the replay's pipeline (the recorded configuration and loci, so the
modes are matched as they were live) with the pre-test model to update: ``--model``, else the
one the session records (the monitor's ``model.json`` attachment, else the model the loci file
embeds: ``service/model_source.py``, the order the replay uses). The update after the
last test point (every matched measurement of the flight) is applied to ``MODEL`` and written
in the same model-file format, the corrections, their sigmas and covariance and the updated
flutter speeds recorded under ``model_update``. ``--loci-out`` also predicts the updated
model's loci (on the session loci's speeds, the model embedded). The output defaults to
``SESSION.updated-model.json`` beside the session (refused if it exists, as every output).
See docs/replay.md.
"""

from __future__ import annotations

import argparse

from flutterwatch.commands._common import add_overwrite_argument, check_not_inputs, check_outputs


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", help="session file (.mcap) written by `flutterwatch monitor`")
    p.add_argument(
        "--model",
        help="the pre-test model JSON (the loci's model); default: the model the session "
        "records (the monitor's --model, else the one its loci file embeds)",
    )
    p.add_argument(
        "--out", help="updated model JSON to write (default: SESSION.updated-model.json)"
    )
    p.add_argument("--loci-out", help="loci JSON of the updated model to write")
    p.add_argument("--loci", help="loci JSON overriding the loci recorded in the session")
    p.add_argument("--alarm-config", help="configuration file overriding the recorded one")
    add_overwrite_argument(p)


def run(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from flutterwatch.predictor.errors import ModelError
    from flutterwatch.predictor.jsonfile import read_json
    from flutterwatch.predictor.loci import compute_loci
    from flutterwatch.predictor.locifile import write_loci
    from flutterwatch.predictor.model import parse_model
    from flutterwatch.predictor.update import corrected_model
    from flutterwatch.replay.run import ReplayConfig, main
    from flutterwatch.service.config import load_config
    from flutterwatch.service.errors import ConfigError
    from flutterwatch.service.model_source import LOCI_KEY, updated_model_document

    out = args.out if args.out is not None else default_out(args.session)
    outputs = [("--out", out), ("--loci-out", args.loci_out)]
    check_outputs(outputs, args.overwrite)
    check_not_inputs(outputs, [args.session, args.model, args.loci, args.alarm_config])
    if args.loci_out is not None and args.loci_out == out:
        raise ConfigError("--out and --loci-out must be different files")
    if args.model is not None:
        raw, pretest = read_json(args.model, "model file", ModelError), args.model
    else:
        raw, pretest = recorded_model_document(args.session, args.loci)
    model = parse_model(raw)
    result = main(
        ReplayConfig(
            session_path=args.session,
            loci_path=args.loci,
            model_path=args.model,
            quiet=True,
            pipeline=load_config(args.alarm_config) if args.alarm_config else None,
            config_path=args.alarm_config,
        )
    )
    rep = result.report
    if rep.get("loci") is None:
        raise ConfigError(
            f"{args.session}: the session has no loci to match the modes to; give "
            "--loci (the loci of --model)"
        )
    done = [u for u in rep.get("model_updates", []) if not u.get("error")]
    if not done:
        why = next(
            (u["error"] for u in reversed(rep.get("model_updates", [])) if u.get("error")),
            "no test point with modes matched to the loci",
        )
        raise ConfigError(f"{args.session}: nothing to update the model from ({why})")
    last = done[-1]
    p = last["parameters"]
    updated = corrected_model(model, p["stiffness_scale"], p["added_damping_ratio"])
    flutter = [
        {k: f[k] for k in ("mode", "flutter_speed_eas_m_s", "flutter_speed_std_eas_m_s")}
        for f in rep["flutter_estimates"]
        if f["method"] == "model_update" and f["test_point"] == last["test_point_id"]
    ]
    record = {
        "session": args.session,
        "recorded_run_id": rep["replay"]["recorded_run_id"],
        "pretest_model": pretest,
        "after_test_point": last["test_point_id"],
        "test_points": last["test_points"],
        "parameters": p,
        "parameters_std": last["parameters_std"],
        "identifiable": last["identifiable"],
        "reasons": last["reasons"],
        "covariance": last["covariance"],
        "parameter_order": ["stiffness_scale", "added_damping_ratio"],
        "chi2": last["chi2"],
        "n_observations": last["n_observations"],
        "flutter_estimates_eas_m_s": flutter,
        "prior": {"stiffness_scale": [1.0, 0.15], "added_damping_ratio": [0.0, 0.02]},
    }
    doc = updated_model_document(raw, updated, record)
    _write(out, doc)
    print(
        f"updated after {last['test_point_id']} ({last['test_points']} test points, "
        f"{last['n_observations']} measured values): stiffness x{p['stiffness_scale']:.4f} ± "
        f"{last['parameters_std']['stiffness_scale']:.4f}, added damping "
        f"{100 * p['added_damping_ratio']:.3f} ± "
        f"{100 * last['parameters_std']['added_damping_ratio']:.3f} %"
    )
    for why in last["reasons"].values():
        print(f"  {why}")
    for f in flutter:
        print(
            f"  mode {f['mode']}: flutter {f['flutter_speed_eas_m_s']:.1f} ± "
            f"{f['flutter_speed_std_eas_m_s']:.1f} m/s EAS"
        )
    print(f"  wrote {out}")
    if args.loci_out is not None:
        from flutterwatch.replay.session import load_loci, open_recorded

        loci, _ = load_loci(open_recorded(args.session), args.loci)
        lo = compute_loci(
            parse_model(json.loads(json.dumps(doc))),
            np.asarray(loci.speeds, float),
            density=loci.density,
            n_modes=len(loci.modes),
        )
        try:
            write_loci(args.loci_out, lo, updated.units, {LOCI_KEY: doc})
        except OSError as exc:
            raise ConfigError(
                f"--loci-out {args.loci_out!r}: cannot write ({exc.strerror})"
            ) from None
        print(f"  wrote {args.loci_out}")
    return 0


def default_out(session: str) -> str:
    """``SESSION.updated-model.json`` beside the session (``flight3.mcap`` ->
    ``flight3.updated-model.json``)."""
    from pathlib import Path

    p = Path(session)
    return str(p.with_name(f"{p.stem}.updated-model.json"))


def recorded_model_document(session: str, loci_path: str | None) -> tuple[dict, str]:
    """The pre-test model file's content the session records, and where it came from: the
    monitor's ``model.json`` attachment, else the ``model_document`` its loci embed."""
    from flutterwatch.replay.run import recorded_model_bytes
    from flutterwatch.replay.session import load_loci, open_recorded
    from flutterwatch.service.errors import ConfigError
    from flutterwatch.service.model_source import LOCI_KEY, MODEL_ATTACHMENT, model_json

    rec = open_recorded(session)
    data = recorded_model_bytes(rec)
    if data is not None:
        where = f"{session}:{MODEL_ATTACHMENT}"
        raw = model_json(data, where)
        if not isinstance(raw, dict):
            raise ConfigError(f"{where}: the model is not a JSON object")
        return raw, where
    loci, desc = load_loci(rec, loci_path)
    raw = getattr(loci, "raw", None) if loci is not None else None
    if isinstance(raw, dict) and isinstance(raw.get(LOCI_KEY), dict):
        where = "--loci" if loci_path is not None else "the session's loci"
        return raw[LOCI_KEY], f"{where} ({LOCI_KEY})"
    raise ConfigError(
        f"{session}: the session records no model (no {MODEL_ATTACHMENT} attachment, and "
        f"{'no loci' if loci is None else 'its loci embed none'}): give --model"
    )


def _write(path: str, doc: dict) -> None:
    import json
    from pathlib import Path

    from flutterwatch.service.errors import ConfigError

    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps(doc, indent=1, allow_nan=False))
        tmp.replace(p)
    except OSError as exc:
        raise ConfigError(f"output {path!r}: cannot write ({exc.strerror})") from None
