"""``flutterwatch identify``: modal identification of a recorded file (CSV, .npy or MCAP)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from flutterwatch.commands._common import add_overwrite_argument, check_not_inputs, check_outputs
from flutterwatch.commands._options import DeprecatedAlias
from flutterwatch.service.errors import ConfigError, DataError, FlutterWatchError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "data",
        help="CSV (header row of channel names, one column per channel), .npy"
        " (n_samples, n_channels) or an MCAP session (.mcap)",
    )
    p.add_argument(
        "--rate",
        type=float,
        help="sample rate [Hz] (required for CSV/.npy; for MCAP "
        "optional, and it must equal the recorded fs_hz)",
    )
    p.add_argument("--channels", nargs="+", help="channels to use, by name (default all)")
    p.add_argument("--names", nargs="+", help=".npy only: names of the columns (default ch0 ..)")
    p.add_argument(
        "--band",
        help="LO:HI range of interest [Hz] (default 0.5:0.4*rate), identified "
        "in sub-bands (around the --loci predictions, else octave-wide)",
    )
    p.add_argument("--references", nargs="+", help="reference channels by name (default all)")
    p.add_argument("--max-order", type=int, default=40, help="largest model order (even)")
    p.add_argument(
        "--block-rows",
        type=int,
        help="Hankel block rows: one hand-sized band instead of the self-sizing sub-bands",
    )
    p.add_argument("--loci", help="loci JSON of `flutterwatch predict` to match modes against")
    p.add_argument(
        "--airspeed",
        "--speed",
        dest="speed",
        type=float,
        metavar="V",
        action=DeprecatedAlias,
        new="--airspeed",
        help="test-point airspeed in the loci's speed unit (the model's, e.g. ft/s for "
        "the BAH wing; EAS); for an MCAP --test-point the recorded EAS is used "
        "(--speed: deprecated alias)",
    )
    p.add_argument(
        "--out",
        help="output JSON file (default: DATA.modes.json beside the data, DATA.ID.modes.json "
        "for an MCAP --test-point ID; refused if it exists, as every output)",
    )
    add_overwrite_argument(p)
    mc = p.add_argument_group(
        "MCAP input (a gap, restart or change of rate/channels in the selection is an error)"
    )
    mc.add_argument(
        "--from",
        dest="start_s",
        type=float,
        metavar="T",
        help="start of the record [s of data time from the first accel sample]",
    )
    mc.add_argument(
        "--to",
        dest="end_s",
        type=float,
        metavar="T",
        help="end of the record [s of data time from the first accel sample]",
    )
    mc.add_argument(
        "--test-point",
        metavar="ID",
        help="only the samples of test point ID (FlightState test_point_id)",
    )
    mc.add_argument("--topic", help="accel topic (default: the session's only one)")


def _band(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise ConfigError(f"--band must be LO:HI in Hz, got {text!r}") from None
    return lo, hi


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_record(path: str, names: list[str] | None = None) -> tuple[np.ndarray, tuple[str, ...]]:
    """Samples (n_samples, n_channels) and channel names from a .csv or .npy file."""
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.is_file():
        raise DataError(f"{p}: no such file")
    if suffix == ".npy":
        try:
            x = np.load(p, allow_pickle=False)
        except (ValueError, EOFError) as exc:
            raise DataError(f"{p}: not a numeric .npy array ({exc})") from None
        if not isinstance(x, np.ndarray):  # np.load opens an .npz archive whatever its name
            x.close()
            raise DataError(f"{p}: an .npz archive named .npy; save one array with np.save")
        if x.ndim == 1:
            x = x[:, None]
        if x.ndim != 2 or not np.issubdtype(x.dtype, np.number):
            raise DataError(
                f"{p}: need a numeric array (n_samples, n_channels), got {x.shape} {x.dtype}"
            )
        cols = tuple(names) if names else tuple(f"ch{k}" for k in range(x.shape[1]))
        if len(cols) != x.shape[1]:
            raise ConfigError(f"--names gives {len(cols)} names for {x.shape[1]} columns")
        return x.astype(float), cols
    if suffix == ".csv":
        try:
            return _read_csv(p)
        except UnicodeDecodeError as exc:
            raise DataError(f"{p}: not UTF-8 text (byte offset {exc.start} of a line)") from None
    raise DataError(f"{p}: unknown data format {suffix!r} (expected .csv, .npy or .mcap)")


def _read_csv(p: Path) -> tuple[np.ndarray, tuple[str, ...]]:
    """Samples and channel names of a CSV file: a header row of names, then numbers."""
    with p.open(encoding="utf-8") as f:
        header = f.readline().strip()
    cols = tuple(c.strip() for c in header.split(","))
    if not header or any(not c for c in cols) or all(_is_number(c) for c in cols):
        raise DataError(f"{p}: first line must be a header of channel names, got {header[:60]!r}")
    try:
        x = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise DataError(f"{p}: non-numeric data ({exc})") from None
    if x.shape[1] != len(cols):
        raise DataError(f"{p}: {x.shape[1]} data columns but {len(cols)} header names")
    return x, cols


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def main(
    data: np.ndarray,
    names: tuple[str, ...],
    rate_hz: float,
    band: tuple[float, float] | None,
    references: list[str] | None,
    max_order: int,
    block_rows: int | None,
    loci_path: str | None,
    speed: float | None,
) -> dict:
    """The identification behind the command: returns the JSON-able result.

    Without ``block_rows`` the defaults size themselves (docs/identify.md): sub-bands over
    ``band`` (default 0.5 Hz .. 0.4 x rate) around the loci's predictions at ``speed``, or
    octave-wide without loci, each decimated and identified on its own, merged.
    """
    from flutterwatch.identify.matching import match_modes, predictions_at
    from flutterwatch.identify.multiband import default_estimator

    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        r, c = bad[0]
        raise DataError(f"channel {names[c]!r} has a non-finite value at sample {r}")
    refs = None
    if references:
        missing = [r for r in references if r not in names]
        if missing:
            raise ConfigError(f"reference channel(s) {missing} not among {list(names)}")
        refs = [names.index(r) for r in references]
    loci = predictions = None
    if loci_path is not None:
        from flutterwatch.predictor.locifile import read_loci

        if speed is None:
            raise ConfigError(
                "--loci needs --airspeed (the test point's airspeed, loci units; "
                "for an MCAP --test-point it is read from the recording)"
            )
        loci = read_loci(loci_path)
        predictions = predictions_at(loci, speed)
    est = default_estimator(
        rate_hz,
        band,
        None if predictions is None else [p.frequency_hz for p in predictions],
        block_rows=block_rows,
        channels=names,
        references=refs,
        max_order=max_order,
    )
    ident = est.partial_fit(data).estimate()
    modes = ident.modes
    loci_info = None
    if loci is not None and predictions is not None:
        modes = match_modes(modes, predictions, names)
        loci_info = {
            "file": str(loci_path),
            "speed": speed,
            "speed_unit": loci.raw.get("units", {}).get("speed"),
        }
    return {
        "modes": [
            {
                "frequency_hz": m.frequency_hz,
                "frequency_hz_std": _finite(m.frequency_hz_std),
                "damping_ratio": m.damping_ratio,
                "damping_ratio_std": _finite(m.damping_ratio_std),
                "predicted_mode": m.predicted_mode,
                "mac": m.mac,
                "quality": list(m.quality),
                "shape_real": [float(v) for v in m.shape.real],
                "shape_imag": [float(v) for v in m.shape.imag],
            }
            for m in modes
        ],
        "channels": list(names),
        "units": {
            "frequency_hz": "Hz",
            "frequency_hz_std": "Hz",
            "damping_ratio": "1",
            "damping_ratio_std": "1",
            "mac": "1",
        },
        "method": "ssi-cov",
        "rate_hz": rate_hz,
        "decimated_rate_hz": ident.rate_hz,
        "duration_s": ident.duration_s,
        "band_hz": list(est.band),
        "bands": [
            {
                "lo_hz": b.lo_hz,
                "hi_hz": b.hi_hz,
                "core_hz": [b.core_lo_hz, b.core_hi_hz],
                "decimated_rate_hz": b.rate_hz,
                "block_rows": b.block_rows,
                "lag_span_s": _finite(b.lag_span_s),
                "n_modes": b.n_modes,
                "error": b.error,
            }
            for b in ident.bands
        ],
        "n_blocks": ident.n_groups,
        "quality": list(ident.quality),
        "loci": loci_info,
    }


def _read(args: argparse.Namespace) -> tuple[np.ndarray, tuple[str, ...], float, dict | None]:
    """Samples, channel names, sample rate and (MCAP) source description from the arguments."""
    mcap_only = [
        f
        for f, v in (
            ("--from", args.start_s),
            ("--to", args.end_s),
            ("--test-point", args.test_point),
            ("--topic", args.topic),
        )
        if v is not None
    ]
    if Path(args.data).suffix.lower() != ".mcap":
        if mcap_only:
            raise ConfigError(f"{', '.join(mcap_only)}: only for MCAP input")
        if Path(args.data).suffix.lower() == ".csv" and Path(args.data).is_file():
            from flutterwatch.commands._identify_input import check_rate, read_csv_record

            csv = read_csv_record(args.data)  # delimiter, units row, time column
            rate = check_rate(args.rate, csv.rate_hz)
            if rate is None:
                raise ConfigError(
                    "--rate is required for a CSV without a time column (the sample rate [Hz])"
                )
            src = {
                "format": "csv",
                "delimiter": csv.delimiter,
                "time_column": csv.time_column,
                "rate_from_time_column_hz": csv.rate_hz,
                **({"channel_units": list(csv.units)} if csv.units else {}),
            }
            return csv.samples, csv.channels, rate, src
        if args.rate is None:
            raise ConfigError("--rate is required for CSV/.npy input (the sample rate [Hz])")
        data, names = read_record(args.data, args.names)
        return data, names, args.rate, None
    from flutterwatch.service.recording.extract import read_mcap_record

    if args.names:
        raise ConfigError("--names: only for .npy input (an MCAP session names its channels)")
    if not Path(args.data).is_file():
        raise DataError(f"{args.data}: no such file")
    import warnings

    with warnings.catch_warnings(record=True) as damage:  # a damaged file: said once, below
        warnings.simplefilter("always")
        try:
            rec = read_mcap_record(
                args.data,
                topic=args.topic,
                start_s=args.start_s,
                end_s=args.end_s,
                test_point=args.test_point,
            )
        except FlutterWatchError as exc:
            if not damage:
                raise
            raise type(exc)(f"{exc}; the file is damaged or unfinished") from None
    for w in damage:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if args.rate is not None and not math.isclose(args.rate, rec.fs_hz, rel_tol=1e-9):
        raise ConfigError(
            f"--rate {args.rate:g} Hz differs from the recorded fs_hz "
            f"{rec.fs_hz:g} Hz (omit --rate for MCAP input)"
        )
    return rec.samples, rec.channels, rec.fs_hz, rec.info()


MAX_RATE_HZ = 1e6  # no accelerometer record is sampled faster; larger values overflow sizes


def default_out(data: str, test_point: str | None) -> str:
    """``DATA.modes.json`` beside the data (``flight3.mcap`` -> ``flight3.modes.json``), with the
    test point for an MCAP selection (``flight3.TP3.modes.json``)."""
    p = Path(data)
    tp = f".{test_point}" if test_point else ""
    return str(p.with_name(f"{p.stem}{tp}.modes.json"))


def run(args: argparse.Namespace) -> int:
    if args.out is None:
        args.out = default_out(args.data, args.test_point)
    check_outputs([("--out", args.out)], args.overwrite, make_parents={"--out"})
    check_not_inputs([("--out", args.out)], [args.data, args.loci])
    if args.rate is not None and not (math.isfinite(args.rate) and 0 < args.rate <= MAX_RATE_HZ):
        raise ConfigError(f"--rate {args.rate:g} Hz must be in (0, {MAX_RATE_HZ:g}]")
    if args.speed is not None and args.loci is None:
        raise ConfigError("--airspeed needs --loci")
    data, names, rate, source = _read(args)
    if args.loci is not None and args.speed is None and args.test_point is not None:
        from flutterwatch.commands._identify_input import recorded_eas_m_s
        from flutterwatch.predictor.locifile import read_loci

        eas = recorded_eas_m_s(args.data, args.test_point)  # the recorded flight state's EAS
        args.speed = eas / read_loci(args.loci).speed_m_s  # in the loci's speed unit
        print(
            f"flutterwatch identify: test point {args.test_point} at {eas:.1f} m/s EAS "
            f"(recorded) = {args.speed:.1f} in the loci's speed unit",
            file=sys.stderr,
        )
    if args.channels:
        missing = [c for c in args.channels if c not in names]
        if missing:
            raise ConfigError(f"channel(s) {missing} not in the data; available: {list(names)}")
        data = data[:, [names.index(c) for c in args.channels]]
    source_names, names = names, tuple(args.channels) if args.channels else names
    result = main(
        data,
        names,
        rate,
        _band(args.band),
        args.references,
        args.max_order,
        args.block_rows,
        args.loci,
        args.speed,
    )
    if source is not None:
        if args.channels and "channel_units" in source:
            source["channel_units"] = [
                source["channel_units"][list(source_names).index(c)] for c in args.channels
            ]
        result["source"] = source
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(json.dumps(result, indent=1, allow_nan=False))
    tmp.replace(out)
    print(f"flutterwatch identify: wrote {out}", file=sys.stderr)
    by_f = [m for m in result["modes"] if "matched_by_frequency_only" in m["quality"]]
    if by_f:  # the mode shapes could not be compared: a weaker match, say so
        print(
            f"flutterwatch identify: warning: {len(by_f)} of {len(result['modes'])} modes matched "
            "by frequency only: the channel names share fewer than two control points with the "
            "loci's (name channels '<point>.acc')",
            file=sys.stderr,
        )
    for m in result["modes"]:
        std = m["damping_ratio_std"]
        print(
            f"{m['frequency_hz']:9.4f} Hz ({2 * math.pi * m['frequency_hz']:8.3f} rad/s)  zeta "
            f"{100 * m['damping_ratio']:.2f}"
            + (f" +/- {100 * std:.2f}" if std is not None else "")
            + " %"
            + (f"  mode {m['predicted_mode']}" if m["predicted_mode"] is not None else "")
            + (f" (MAC {m['mac']:.2f})" if m["mac"] is not None else "")
            + (f"  [{', '.join(m['quality'])}]" if m["quality"] else "")
        )
    return 0
