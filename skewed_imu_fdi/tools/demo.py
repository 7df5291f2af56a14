"""demo: the main job offline — simulate the default scenario, replay it through the FDI
with MVT and with GLT, and print what happened against the ground truth.

    python -m skewed_imu_fdi.tools.demo [--scenario FILE.yaml] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..cli.common import fail
from ..cli.replay import fdi_config_from_file, replay
from ..cli.simulate import load_scenario, truth_record, write_scenario_bag
from ..core.config import ConfigError, first_paragraph
from ..core.isolability import isolability
from ..io.bags import BagError, read_messages, stamp_to_ns
from ..io.jsonio import write_json
from ..io.threads import one_blas_thread

PROG = "demo"
DEFAULT_SCENARIO = "scenarios/double_fault_dodecahedron6.yaml"


def config_dir() -> Path:
    """The package's config/ folder: the source tree's when run from a clone (its scenario
    files name bags by paths relative to it), else the installed share/ folder."""
    source = Path(__file__).resolve().parents[2] / "config"
    if (source / "scenarios").is_dir():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("skewed_imu_fdi")) / "config"
    except Exception:  # no ament index on the path: nothing better to offer
        return source


def truth_rates(bag: Path) -> dict[int, np.ndarray]:
    out = {}
    for _, _, m in read_messages(bag, "sim/truth"):
        w = m.angular_velocity
        out[stamp_to_ns(m.header.stamp)] = np.array([w.x, w.y, w.z])
    return out


def rate_error(output: Path, truth: dict[int, np.ndarray]) -> tuple[int, float, float]:
    """(epochs with a rate, RMS error norm, mean normalised error squared) of fdi/imu."""
    errs, nees = [], []
    for _, _, m in read_messages(output, "fdi/imu"):
        ns = stamp_to_ns(m.header.stamp)
        w = m.angular_velocity
        e = np.array([w.x, w.y, w.z]) - truth[ns]
        cov = np.asarray(m.angular_velocity_covariance).reshape(3, 3)
        errs.append(float(e @ e))
        nees.append(float(e @ np.linalg.solve(cov, e)))
    return len(errs), float(np.sqrt(np.mean(errs))), float(np.mean(nees))


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    ap = argparse.ArgumentParser(prog=PROG, description=first_paragraph(__doc__))
    ap.add_argument("--scenario", type=Path, default=None,
                    help=f"scenario parameter file (default config/{DEFAULT_SCENARIO})")
    ap.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    args = ap.parse_args(argv)
    scenario_file = args.scenario or config_dir() / DEFAULT_SCENARIO
    out = args.out
    try:
        scenario, warnings = load_scenario(scenario_file)
        for w in warnings:
            print(f"{PROG}: warning: {w}", file=sys.stderr)
        out.mkdir(parents=True, exist_ok=True)
        bag = out / "input"
        n = write_scenario_bag(scenario, bag, overwrite=True)
        truth = truth_record(scenario)
        write_json(out / "truth.json", truth)
        print(f"Scenario {scenario_file.name}: {scenario.geometry.n} gyros, {n} epochs at "
              f"{scenario.rate_hz:g} Hz, noise {scenario.noise_stddev:.3g} rad/s")
        print("  " + isolability(scenario.geometry).text().replace("\n", "\n  "))
        for f in scenario.faults:
            print(f"  injected: {f.kind} of {f.magnitude / scenario.noise_stddev:.0f} sigma "
                  f"on {f.sensor} at {f.start:.3f} s")
        t0 = scenario.start_time
        first_fault = min((f.start for f in scenario.faults), default=None)
        faulty = sorted({f.sensor for f in scenario.faults})
        truth_w = truth_rates(bag)
        base = fdi_config_from_file(scenario_file)
        for detector in ("mvt", "glt"):
            cfg = base.replaced(detector=detector)
            result = replay(bag, cfg, output=out / f"fdi_{detector}", overwrite=True)
            s = result.summary
            write_json(out / f"events_{detector}.json", s)
            name = ("mean value test, isolation by excluded-sensor hypotheses" if detector == "mvt"
                    else "generalized likelihood test, max-DFI isolation")
            print(f"\n{detector.upper()} ({name}):")
            for ev in s["events"]:
                t = ev["stamp"] - t0
                after = (f" ({int(round(1e3 * (t - first_fault)))} ms after the fault)"
                         if first_fault is not None else "")
                who = ", ".join(ev["sensors"]) or "-"
                print(f"  {t:7.3f} s  {ev['kind']:<10} {who}{after}")
            if not s["events"]:
                print("  no fault detected")
            wrong = sorted(set(s["excluded"]) - set(faulty))
            missed = sorted(set(faulty) - set(s["excluded"]))
            verdict = "correct" if not wrong and not missed else (
                f"WRONG: excluded healthy {', '.join(wrong)}" if wrong else
                f"not isolated: {', '.join(missed)}")
            print(f"  excluded: {', '.join(s['excluded']) or 'none'} -> {verdict}; "
                  f"redundancy mode: {s['mode']}")
            count, rms, nees = rate_error(out / f"fdi_{detector}", truth_w)
            print(f"  rate published on {count} of {n} epochs, RMS error {rms:.3g} rad/s, "
                  f"mean NEES {nees:.2f} (3 when consistent)")
        print(f"\nBags and JSON in {out}/ (replay them with: replay {bag} --params-file "
              f"{scenario_file})")
    except (BagError, ConfigError, OSError) as exc:
        fail(PROG, str(exc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
