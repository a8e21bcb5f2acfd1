"""How far the regressor inputs of one transit move with the detector noise σ (issue 11).

One paper-scene transit (paper Fig. 2: R = 400 px, D = 340.3 px, φ = −0.178 rad,
Ω = 250 rad/s; peak SNR ≈ 450 at σ = 2) is padded with baseline, and ``--draws`` noise
realizations (antithetic pairs z, −z, the same at every σ) are drawn from a seeded Generator; each goes through the detector and is
parameterized with tails of random length (``Burst.with_tails``, the paper's nuisance, so the
spread includes it) by ``parameterize`` (preset ``--preset``) in feature schemas v2 and v3. For every input the
table prints the shift of its mean between σ = 2 and σ = ``--sigma`` in units of its
σ = 2 spread (std): |shift| < 1 means the noise moves the input less than its own scatter.
Inputs that depend on the noise by definition (peak SNR, r², max error, K of the first fit)
are marked ``*``.

    python benchmarks/bench_invariance.py [--sigma 6] [--draws 30] [--preset fast] [--seed 1]
"""

from __future__ import annotations

import argparse

import numpy as np

from angvel.instrument.signal.analysis import parameterize
from angvel.instrument.signal.detector import DetectorSettings, detect_bursts
from angvel.instrument.signal.features import FeatureSchema
from angvel.instrument.signal.presets import get_preset
from angvel.instrument.sim.scene import load_scene
from angvel.instrument.sim.simulator import Simulator
from angvel.instrument.sim.trajectory import ArcTrajectory

NOISE_DEFINED = ("peak_snr", "r2", "max_error", "n_gaussians_first")
PAD = 3000


def noise_draws(n_samples: int, draws: int, rng: np.random.Generator) -> np.ndarray:
    """(draws, n_samples) unit white noise in antithetic pairs (z, −z): the term linear in the
    noise cancels in a mean over the draws, which then shows the shift of the mean itself."""
    z = rng.standard_normal((draws // 2 + draws % 2, n_samples))
    return np.concatenate([z, -z])[:draws]


def features_at(clean, sigma, z, tail_seeds, settings, schema, preset):
    """Features of ``clean`` + σ·z for each row of z; the tails of draw i come from a generator
    seeded by tail_seeds[i]. Rows of draws without exactly one accepted burst are left out."""
    x0 = np.concatenate([np.zeros(PAD), clean, np.zeros(PAD)])
    rows = []
    for zi, ts in zip(z, tail_seeds):
        bursts = [b for b in detect_bursts(x0 + sigma * zi, settings) if b.ok]
        if len(bursts) != 1:
            continue
        _, _, samples = bursts[0].with_tails(np.random.default_rng(ts))
        _, feats = parameterize(samples, bursts[0], settings.fs, schema, preset)
        if feats is not None:
            rows.append(feats)
    return np.array(rows).reshape(-1, len(schema))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sigma", type=float, default=6.0, help="noise σ compared with σ = 2")
    ap.add_argument("--draws", type=int, default=30)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    scene = load_scene("paper")
    settings = DetectorSettings.for_scene(scene)
    clean = Simulator(scene.with_detector(noise_std=0.0)).transit(
        ArcTrajectory(R=400.0, D=340.3, phi=-0.178, omega=250.0)).signal
    preset = get_preset(args.preset)
    print(f"transit: {clean.size} samples, peak {clean.max():.4g}; {args.draws} draws per σ, preset {args.preset}")
    print(f"shift of the mean, σ = 2 → {args.sigma:g}, in units of the σ = 2 std (* = noise-defined input)\n")
    rng = np.random.default_rng(args.seed)
    z = noise_draws(clean.size + 2 * PAD, args.draws, rng)
    tail_seeds = rng.integers(0, 2**32, args.draws)
    tables = {}
    for version in (2, 3):
        schema = FeatureSchema(8, version)
        f2 = features_at(clean, 2.0, z, tail_seeds, settings, schema, preset)
        fx = features_at(clean, args.sigma, z, tail_seeds, settings, schema, preset)
        sd = f2.std(axis=0, ddof=1)
        shift = (fx.mean(axis=0) - f2.mean(axis=0)) / np.where(sd > 0, sd, np.nan)
        tables[version] = (schema.names, shift, len(f2), len(fx))
    for version, (names, shift, n2, nx) in tables.items():
        print(f"schema v{version} ({n2} / {nx} accepted draws)")
        bad = []
        for name, s in zip(names, shift):
            mark = "*" if name in NOISE_DEFINED else " "
            print(f"  {mark} {name:20s} {s:+8.2f}")
            if name not in NOISE_DEFINED and not abs(s) < 1:
                bad.append(name)
        worst = np.nanmax(np.abs([s for n, s in zip(names, shift) if n not in NOISE_DEFINED]))
        print(f"  -> v{version}: {len(bad)} inputs shift by ≥ 1 std (worst {worst:.2f}): {', '.join(bad) or 'none'}\n")


if __name__ == "__main__":
    main()
