"""localization_study: the Fig. 2 experiment, cooperative localization (Sec. III, VI-A).

N agents walk in random directions with 10 mm steps in a 1 x 1 m walled field
(:mod:`swarm_sim.measurements`, Eq. 1-2); every agent measures its odometry step and the
bearings of the N-1 others; the agents' filters estimate their positions from random initial
estimates over the whole field. Every estimator sees the same worlds and the same
measurements (one seed), side by side:

- ``joint`` (our default, :mod:`swarm_agent.localization.joint`): each agent's local joint EKF,
  sharing only its own estimate and covariance;
- ``paper`` (Sec. III as written, :mod:`swarm_agent.localization.paper`), under the chosen
  readings of Eq. 4 (``paper``: literal in metres, ``paper_sqrt``: square roots,
  ``paper_literal_mm``: literal in millimetres);
- ``centralized``: one joint EKF over all 2N coordinates with all N(N-1) bearings;
- ``dead_reckoning``: each agent integrates its own odometry from its *true* start (from the
  random start it would keep the initial error, about 0.5 m).

The exchange, each time-step k: every agent predicts with d_i(k) and shares that prior; every
agent updates with its bearings against the peers' priors of step k (the ``joint`` filter also
gets their posteriors of k-1, which it uses for their motion); the anchor (agent 0 unless
``--no-anchor``) knows its position and shares it with zero covariance.

Errors (reported in mm at the steps 100, 500, 1000, 1500 that the run reaches, and at the last
one): per run, the mean over the non-anchor agents of |x~_i - x_i| (``mean_error_mm`` is the
mean over runs, ``p90_error_mm`` the 90th percentile over runs); ``relative_mean_error_mm`` is
the same over all agents after removing the swarm's mean offset (the error of the swarm's
distribution, the only one defined without an anchor); ``shape_mean_error_mm`` after removing
offset, rotation and scale (a least-squares similarity); ``scale_factor`` the estimated
swarm's size over the true one; ``nees_mean`` the filters' normalised estimation error
squared (2 for a consistent 2-D estimate; with an anchor only). Without an anchor the
absolute error is undefined (bearings and odometry leave the translation unobservable) and
``mean_error_mm`` is the relative one; the ``joint`` variant then lets agent 0 fix the gauge
(a pseudo-anchor at its dead-reckoned estimate), the others have no such help. A run has
diverged if its error at the last step is above 50 mm. ``wall_s`` is the whole study's wall
time, ``filter_wall_s`` each estimator's own share of it and ``filter_cpu_s`` that share in
CPU time (the process's; on a shared machine the wall time grows with the load).
"""

from __future__ import annotations

import abc
import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, List, Optional

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from swarm_agent.core import INITIAL_SIGMA
from swarm_agent.localization.baselines import CentralizedEKF, DeadReckoning
from swarm_agent.localization.joint import JointEKF, PeerEstimates
from swarm_agent.localization.paper import PaperEKF
from swarm_msgs_py.types import NoiseSpec
from swarm_sim.measurements import PAPER_FIELD, PAPER_STEP, BearingWorld, Measurements, \
    paper_noise

FloatArray = NDArray[np.float64]

#: The paper's figure: the mean error converges to 8 mm after 1000 steps (Fig. 2).
PAPER_FIG2 = {'mean_error_mm': 8.0, 'step': 1000}
#: Checkpoints of the JSON (those the run reaches), and the divergence threshold [m].
CHECKPOINTS = (100, 500, 1000, 1500)
DIVERGED = 0.05
#: The estimators the study knows, in the order they are reported.
ESTIMATORS = ('joint', 'paper', 'paper_sqrt', 'paper_literal_mm', 'centralized',
              'dead_reckoning')
MOTIONS = {'random-walk': 1.0, 'straight': 0.0}
#: The initial estimates: the paper's random start, or the known deployment of a live run
#: (with the live agents' initial standard deviation).
STARTS = ('random', 'known')
KNOWN_START_SIGMA = INITIAL_SIGMA
#: Settings of the joint filter that --joint-option may change (research; see JointEKF).
JOINT_OPTIONS = {'fusion_inflation': float, 'follow_steps': int, 'follow_fraction': float,
                 'follow_noise': float, 'ray_init': bool, 'ray_length': float}


@dataclass
class StudyConfig:
    """The settings of one study (see the module docstring and ``--help``)."""

    agents: int = 10
    runs: int = 50
    steps: int = 1500
    seed: int = 0
    anchor: bool = True
    variant: str = 'joint'
    eq4: str = 'literal'
    eq4_unit: str = 'm'
    noise_reading: str = 'std'
    motion: str = 'random-walk'
    baselines: tuple[str, ...] = ESTIMATORS
    max_peers: int = 9
    joint_options: dict[str, float] = field(default_factory=dict)
    start: str = 'random'

    def validate(self) -> None:
        """Raise ValueError with the reason if a setting is out of range."""
        if self.agents < 3:
            raise ValueError(f'--agents must be >= 3 (bearings need three agents to fix a '
                             f'shape), got {self.agents}')
        if self.runs < 1 or self.steps < 1:
            raise ValueError('--runs and --steps must be >= 1')
        if self.variant not in ('joint', 'paper'):
            raise ValueError(f"--variant must be 'joint' or 'paper', got {self.variant!r}")
        if self.eq4 not in ('literal', 'sqrt') or self.eq4_unit not in ('m', 'mm'):
            raise ValueError('--eq4 must be literal or sqrt and --eq4-unit m or mm')
        if self.noise_reading not in ('std', 'variance'):
            raise ValueError('--noise-reading must be std or variance')
        if self.motion not in MOTIONS:
            raise ValueError(f'--motion must be one of {sorted(MOTIONS)}')
        if self.start not in STARTS:
            raise ValueError(f'--start must be one of {", ".join(STARTS)}')
        unknown = set(self.baselines) - set(ESTIMATORS)
        if unknown:
            raise ValueError(f'unknown baseline(s) {sorted(unknown)}: choose from '
                             f'{", ".join(ESTIMATORS)}')
        if self.max_peers < 1:
            raise ValueError(f'--max-peers must be >= 1, got {self.max_peers}')
        bad = set(self.joint_options) - set(JOINT_OPTIONS)
        if bad:
            raise ValueError(f'unknown --joint-option {sorted(bad)}: choose from '
                             f'{", ".join(JOINT_OPTIONS)}')

    @property
    def main_name(self) -> str:
        """The JSON name of the estimator under study."""
        if self.variant == 'joint':
            return 'joint'
        if self.eq4 == 'sqrt':
            return 'paper_sqrt'
        return 'paper' if self.eq4_unit == 'm' else 'paper_literal_mm'


# -- the estimators, each behind step(measurements, truth) and estimate() --------------------

class _Runner(abc.ABC):
    """One estimator over all runs: ``step`` once per time-step, ``estimate`` after it."""

    wall_s = 0.0
    cpu_s = 0.0

    @abc.abstractmethod
    def step(self, meas: Measurements, truth: FloatArray) -> None:
        """Advance every run by one time-step with its measurements."""

    @abc.abstractmethod
    def estimate(self) -> tuple[FloatArray, FloatArray | None]:
        """Return the estimates (R, N, 2) [m] and their covariances (or None)."""


def _share(x: FloatArray, P: FloatArray, receivers: int) -> tuple[FloatArray, FloatArray]:
    """Broadcast the (R, N, ...) shared estimates to every receiving filter (R, receivers, ...)."""
    return (np.broadcast_to(x[:, None], (x.shape[0], receivers) + x.shape[1:]),
            np.broadcast_to(P[:, None], (P.shape[0], receivers) + P.shape[1:]))


class _PaperRunner(_Runner):
    def __init__(self, n: int, noise: NoiseSpec, x0: FloatArray, P0: float,
                 anchor: int | None, truth: FloatArray, eq4: str, unit: float) -> None:
        R = x0.shape[0]
        self.n, self.anchor = n, anchor
        self.f = PaperEKF(np.broadcast_to(np.arange(n), (R, n)), n, noise, x0,
                          P0 * np.eye(2), eq4, unit)
        self._fix(truth)

    def _fix(self, truth: FloatArray) -> None:
        if self.anchor is not None:
            where = np.zeros(self.f.x.shape[:-1], dtype=bool)
            where[:, self.anchor] = True
            self.f.x[where] = truth[:, self.anchor]
            self.f.P[where] = 0.0

    def step(self, meas: Measurements, truth: FloatArray) -> None:
        self.f.predict(meas.odometry)
        self._fix(truth)
        x, P = self.f.estimate()
        self.f.update(meas.bearings, *_share(x, P, self.n))
        self._fix(truth)

    def estimate(self) -> tuple[FloatArray, FloatArray | None]:
        return self.f.estimate()


class _JointRunner(_Runner):
    """Our filter; without an anchor, agent 0 fixes the gauge.

    The gauge agent dead-reckons from its own (random) start and shares that with zero
    covariance, a pseudo-anchor that every other agent localizes against, so that all agents
    estimate in one frame (bearings and odometry cannot tell where that frame is; the
    relative error does not depend on it).
    """

    def __init__(self, n: int, noise: NoiseSpec, x0: FloatArray, P0: float,
                 anchor: int | None, truth: FloatArray, max_peers: int,
                 options: dict[str, float]) -> None:
        R = x0.shape[0]
        self.n = n
        self.anchor = 0 if anchor is None else anchor
        self.known = truth[:, self.anchor] if anchor is not None else x0[:, self.anchor]
        self.gauge = anchor is None
        self.ids = np.array([i for i in range(n) if i != self.anchor])
        self.f = JointEKF(np.broadcast_to(self.ids, (R, self.ids.size)), n, noise,
                          x0[:, self.ids], P0 * np.eye(2), self.anchor,
                          None if self.gauge else PAPER_FIELD, max_peers=max_peers,
                          **options)  # type: ignore[arg-type]
        self.previous: tuple[FloatArray, FloatArray] | None = None
        self.x, self.P = self._all(*self.f.estimate())

    def _all(self, x: FloatArray, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Every agent's shared estimate (the anchor's: its known position, zero covariance)."""
        R = x.shape[0]
        xa, Pa = np.zeros((R, self.n, 2)), np.zeros((R, self.n, 2, 2))
        xa[:, self.ids], Pa[:, self.ids] = x, P
        xa[:, self.anchor] = self.known
        return xa, Pa

    def step(self, meas: Measurements, truth: FloatArray) -> None:
        self.known = self.known + meas.odometry[:, self.anchor] if self.gauge \
            else truth[:, self.anchor]
        self.f.predict(meas.odometry[:, self.ids])
        x, P = self._all(*self.f.estimate())
        k = self.ids.size
        prev = (None, None) if self.previous is None else _share(*self.previous, k)
        self.f.update(meas.bearings[:, self.ids],
                      PeerEstimates(*_share(x, P, k), prev[0], prev[1]))
        self.x, self.P = self._all(*self.f.estimate())
        self.previous = (self.x, self.P)

    def estimate(self) -> tuple[FloatArray, FloatArray | None]:
        return self.x, self.P


class _CentralizedRunner(_Runner):
    def __init__(self, n: int, noise: NoiseSpec, x0: FloatArray, P0: float,
                 anchor: int | None, truth: FloatArray) -> None:
        self.anchor = anchor
        self.f = CentralizedEKF(n, noise, x0, P0, anchor)
        if anchor is not None:
            self.f.set_anchor(truth[:, anchor])

    def step(self, meas: Measurements, truth: FloatArray) -> None:
        self.f.predict(meas.odometry)
        if self.anchor is not None:
            self.f.set_anchor(truth[:, self.anchor])
        self.f.update(meas.bearings)

    def estimate(self) -> tuple[FloatArray, FloatArray | None]:
        return self.f.estimate()


class _DeadReckoningRunner(_Runner):
    def __init__(self, n: int, noise: NoiseSpec, x0: FloatArray, P0: float,
                 anchor: int | None, truth: FloatArray) -> None:
        self.f = DeadReckoning(noise, truth.copy(), 0.0)

    def step(self, meas: Measurements, truth: FloatArray) -> None:
        self.f.predict(meas.odometry)

    def estimate(self) -> tuple[FloatArray, FloatArray | None]:
        return self.f.x, None


def _factories(cfg: StudyConfig) -> dict[str, Callable[..., _Runner]]:
    unit = 1.0 if cfg.eq4_unit == 'm' else 1e-3
    # From the known start the first estimate is the start, not a point on the anchor's ray.
    joint_options = ({'ray_init': False} if cfg.start == 'known' else {}) | cfg.joint_options
    return {
        'joint': lambda *a: _JointRunner(*a, cfg.max_peers, joint_options),
        'paper': lambda *a: _PaperRunner(*a, 'literal', 1.0),
        'paper_sqrt': lambda *a: _PaperRunner(*a, 'sqrt', 1.0),
        'paper_literal_mm': lambda *a: _PaperRunner(*a, 'literal', 1e-3),
        'centralized': _CentralizedRunner,
        'dead_reckoning': _DeadReckoningRunner,
        '_main_paper': lambda *a: _PaperRunner(*a, cfg.eq4, unit),
    }


# -- the error measures ---------------------------------------------------------------------

def error_measures(est: FloatArray, truth: FloatArray, anchor: int | None
                   ) -> dict[str, FloatArray]:
    """Per-run errors [m] of estimated positions ``est`` against ``truth`` (R, N, 2).

    Returns
    -------
    dict of (R,) arrays
        ``absolute`` (mean over the non-anchor agents), ``relative`` (all agents, the mean
        offset removed), ``shape`` (all agents, the least-squares similarity removed),
        ``scale`` (the estimated swarm's size over the true one, about the centroids).
    """
    err = np.linalg.norm(est - truth, axis=-1)
    if anchor is not None:
        err = np.delete(err, anchor, axis=-1)
    e = est - est.mean(axis=-2, keepdims=True)
    t = truth - truth.mean(axis=-2, keepdims=True)
    relative = np.linalg.norm(e - t, axis=-1).mean(axis=-1)
    ze, zt = e[..., 0] + 1j * e[..., 1], t[..., 0] + 1j * t[..., 1]
    power = np.sum(np.abs(ze) ** 2, axis=-1)
    a = np.sum(np.conj(ze) * zt, axis=-1) / np.where(power > 0.0, power, 1.0)
    shape = np.abs(a[..., None] * ze - zt).mean(axis=-1)
    scale = np.sqrt(power / np.maximum(np.sum(np.abs(zt) ** 2, axis=-1), 1e-300))
    return {'absolute': err.mean(axis=-1), 'relative': relative, 'shape': shape,
            'scale': scale}


def nees(est: FloatArray, cov: FloatArray, truth: FloatArray, anchor: int | None
         ) -> FloatArray:
    """Per-run mean NEES e^T P^-1 e over the non-anchor agents (2 if consistent)."""
    e = est - truth
    P = cov + 1e-18 * np.eye(2)
    q = np.einsum('...a,...a->...', e, np.linalg.solve(P, e[..., None])[..., 0])
    if anchor is not None:
        q = np.delete(q, anchor, axis=-1)
    return q.mean(axis=-1)


# -- the study ------------------------------------------------------------------------------

def run_study(cfg: StudyConfig, progress: bool = False) -> tuple[dict[str, Any],
                                                                 dict[str, FloatArray]]:
    """Run the study; return the JSON-ready result and the per-step error curves [m].

    The curves are ``{name: (steps, runs)}`` of the headline error (absolute with an anchor,
    relative without).
    """
    cfg.validate()
    t_start = time.perf_counter()
    N, R, K = cfg.agents, cfg.runs, cfg.steps
    anchor = 0 if cfg.anchor else None
    noise = paper_noise(cfg.noise_reading)  # type: ignore[arg-type]
    world = BearingWorld(N, (R,), noise, PAPER_FIELD, PAPER_STEP, MOTIONS[cfg.motion])
    world_rng, init_rng = (np.random.default_rng(s)
                           for s in np.random.SeedSequence(cfg.seed).spawn(2))
    state = world.reset(world_rng)
    if cfg.start == 'known':
        # The deployment, as the live system starts: every estimate at the true start,
        # with the live agents' initial standard deviation.
        x0, P0 = state.positions.copy(), KNOWN_START_SIGMA ** 2
    else:
        x0 = init_rng.uniform(PAPER_FIELD[:, 0], PAPER_FIELD[:, 1], size=(R, N, 2))
        P0 = float(np.max(np.diff(PAPER_FIELD)) ** 2 / 12.0)      # uniform over the field
    names = [cfg.main_name] + [e for e in ESTIMATORS
                               if e != cfg.main_name and e in cfg.baselines]
    make = _factories(cfg)
    runners = {}
    for name in names:
        key = '_main_paper' if name == cfg.main_name and cfg.variant == 'paper' else name
        t, c = time.perf_counter(), time.process_time()
        runners[name] = make[key](N, noise, x0.copy(), P0, anchor, state.positions)
        runners[name].wall_s = time.perf_counter() - t
        runners[name].cpu_s = time.process_time() - c
    # Without an anchor the frame is unobservable from a random start (relative error); from
    # the known start it is the start's, and the error is absolute, as in a live run.
    headline = 'absolute' if anchor is not None or cfg.start == 'known' else 'relative'
    curves = {name: np.zeros((K, R)) for name in names}
    marks = sorted({c for c in CHECKPOINTS if c <= K} | {K})
    at: dict[str, dict[int, dict[str, FloatArray]]] = {name: {} for name in names}
    for k in tqdm(range(1, K + 1), desc='localization_study', unit='step',
                  disable=not progress, leave=False):
        state, meas = world.step(world_rng, state)
        for name, runner in runners.items():
            t, c = time.perf_counter(), time.process_time()
            runner.step(meas, state.positions)
            runner.wall_s += time.perf_counter() - t
            runner.cpu_s += time.process_time() - c
            est, cov = runner.estimate()
            if k in marks:
                m = error_measures(est, state.positions, anchor)
                if cov is not None and anchor is not None:
                    m['nees'] = nees(est, cov, state.positions, anchor)
                at[name][k] = m
                curves[name][k - 1] = m[headline]
            else:
                curves[name][k - 1] = error_measures(est, state.positions, anchor)[headline]
    result = {name: _summary(at[name], curves[name], runners[name], headline)
              for name in names}
    out: dict[str, Any] = {
        'agents': N, 'runs': R, 'steps': K, 'seed': cfg.seed,
        'variant': cfg.main_name, 'anchor': anchor,
        'error': headline,
        **result[cfg.main_name],
        'baselines': {name: result[name] for name in names[1:]},
        'paper_fig2': PAPER_FIG2,
        'settings': {
            'field_m': PAPER_FIELD.tolist(), 'step_m': PAPER_STEP,
            'sigma_theta_deg': math.degrees(noise.sigma_theta), 'sigma_v_m': noise.sigma_v,
            'noise_reading': cfg.noise_reading, 'motion': cfg.motion,
            'eq4': cfg.eq4, 'eq4_unit': cfg.eq4_unit,
            'initial_estimates': ('the true start, sigma %g m' % KNOWN_START_SIGMA
                                  if cfg.start == 'known' else 'uniform over the field'),
            'dead_reckoning_start': 'true positions',
            'diverged_above_mm': 1e3 * DIVERGED,
            'joint_max_peers': cfg.max_peers,
            'joint_options': cfg.joint_options,
        },
        'wall_s': time.perf_counter() - t_start,
    }
    return out, curves


def _summary(at: dict[int, dict[str, FloatArray]], curve: FloatArray, runner: _Runner,
             headline: str) -> dict[str, Any]:
    def per_step(key: str, f: Callable[[FloatArray], float], scale: float = 1e3
                 ) -> dict[str, float]:
        return {str(k): float(scale * f(m[key])) for k, m in at.items() if key in m}

    s: dict[str, Any] = {
        'mean_error_mm': per_step(headline, np.mean),
        'p90_error_mm': per_step(headline, lambda v: np.percentile(v, 90)),
        'relative_mean_error_mm': per_step('relative', np.mean),
        'shape_mean_error_mm': per_step('shape', np.mean),
        'scale_factor': per_step('scale', np.mean, 1.0),
        'diverged_runs': int(np.sum(curve[-1] > DIVERGED)),
        'filter_wall_s': runner.wall_s,
        'filter_cpu_s': runner.cpu_s,
    }
    if any('nees' in m for m in at.values()):
        s['nees_mean'] = per_step('nees', np.mean, 1.0)
    return s


# -- the figure -----------------------------------------------------------------------------

def plot_study(result: dict[str, Any], curves: dict[str, FloatArray], path: Path) -> None:
    """Write the Fig. 2 fan plot: mean and percentile bands over runs, the baselines' means."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    main = result['variant']
    c = 1e3 * curves[main]
    k = np.arange(1, c.shape[0] + 1)
    fig, ax = plt.subplots(figsize=(8.0, 5.0))
    for lo, hi, alpha in ((5, 95, 0.15), (10, 90, 0.2), (25, 75, 0.3)):
        ax.fill_between(k, np.percentile(c, lo, axis=1), np.percentile(c, hi, axis=1),
                        color='tab:blue', alpha=alpha, lw=0,
                        label=f'{main}: {lo}-{hi} % of runs')
    ax.plot(k, c.mean(axis=1), color='tab:blue', lw=2, label=f'{main}: mean')
    styles = {'centralized': ('k', '--'), 'paper': ('tab:red', '-'),
              'paper_sqrt': ('tab:orange', '-'), 'paper_literal_mm': ('tab:brown', ':'),
              'dead_reckoning': ('tab:gray', '-.'), 'joint': ('tab:blue', '--')}
    for name, curve in curves.items():
        if name != main:
            color, ls = styles.get(name, ('tab:green', '-'))
            ax.plot(k, 1e3 * curve.mean(axis=1), color=color, ls=ls, lw=1.2,
                    label=f'{name}: mean')
    ax.plot([PAPER_FIG2['step']], [PAPER_FIG2['mean_error_mm']], marker='*', ms=14,
            color='gold', mec='k', ls='none', label='the paper: 8 mm at step 1000')
    ax.set_yscale('log')
    ax.set_xlim(1, k[-1])
    ax.set_xlabel('time-step k')
    what = 'absolute' if result['error'] == 'absolute' else 'relative (offset removed)'
    ax.set_ylabel(f'estimation error, {what} [mm]')
    s = result['settings']
    start = ', known start' if s['initial_estimates'].startswith('the true start') else ''
    ax.set_title(f"Fig. 2: N = {result['agents']}, {result['runs']} runs, {s['motion']}, "
                 f"anchor {result['anchor']}{start}, seed {result['seed']}", fontsize=10)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7, loc='upper right', ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# -- the command line -----------------------------------------------------------------------

def _int_at_least(low: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'not an integer: {text!r}') from None
        if v < low:
            raise argparse.ArgumentTypeError(f'must be >= {low}, got {v}')
        return v
    return parse


def _names(text: str) -> tuple[str, ...]:
    if text == 'all':
        return ESTIMATORS
    if text == 'none':
        return ()
    names = tuple(t.strip() for t in text.split(',') if t.strip())
    bad = [t for t in names if t not in ESTIMATORS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown estimator(s) {', '.join(bad)}: choose "
                                         f"from all, none, {', '.join(ESTIMATORS)}")
    return names


def _joint_option(text: str) -> tuple[str, float]:
    name, sep, value = text.partition('=')
    if not sep or name not in JOINT_OPTIONS:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE with NAME one of "
                                         f"{', '.join(JOINT_OPTIONS)}, got {text!r}")
    kind = JOINT_OPTIONS[name]
    try:
        if kind is bool:
            if value.lower() not in ('true', 'false', '1', '0'):
                raise ValueError
            return name, value.lower() in ('true', '1')
        v = kind(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{name}: not a {kind.__name__}: {value!r}') from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f'{name}: not finite: {value!r}')
    return name, v


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='localization_study', description=__doc__.split('\n')[0])
    p.add_argument('--agents', type=_int_at_least(3), default=10, help='N (default 10)')
    p.add_argument('--runs', type=_int_at_least(1), default=50, help='runs (default 50)')
    p.add_argument('--steps', type=_int_at_least(1), default=1500,
                   help='time-steps (default 1500)')
    p.add_argument('--seed', type=_int_at_least(0), default=0, help='random seed (default 0)')
    p.add_argument('--anchor', action=argparse.BooleanOptionalAction, default=True,
                   help='agent 0 knows its position (default: --anchor)')
    p.add_argument('--variant', choices=('joint', 'paper'), default='joint',
                   help='the estimator under study (default joint, ours)')
    p.add_argument('--eq4', choices=('literal', 'sqrt'), default='literal',
                   help="--variant paper: Eq. 4 as printed or with square roots (default "
                        "literal)")
    p.add_argument('--eq4-unit', choices=('m', 'mm'), default='m',
                   help='--variant paper: the length unit of the literal Eq. 4 (default m)')
    p.add_argument('--noise-reading', choices=('std', 'variance'), default='std',
                   help='5 deg and 1 mm as standard deviations or variances (default std)')
    p.add_argument('--motion', choices=sorted(MOTIONS), default='random-walk',
                   help='a fresh random direction every step, or straight runs that reflect '
                        'off the walls (default random-walk)')
    p.add_argument('--start', choices=STARTS, default='random',
                   help="the initial estimates: uniform over the field (the paper's Fig. 2, "
                        "default) or the true start (known, as in a live run; the error is "
                        "then absolute with or without an anchor)")
    p.add_argument('--baselines', type=_names, default=ESTIMATORS, metavar='LIST',
                   help=f"the other estimators to run beside it: 'all' (default), 'none' or "
                        f"a comma-separated list of {', '.join(ESTIMATORS)}")
    p.add_argument('--max-peers', type=_int_at_least(1), default=9, metavar='K',
                   help='the joint variant keeps K peers in each agent\'s filter (the K after '
                        'it in id order; default 9, all of them up to N = 11)')
    p.add_argument('--joint-option', type=_joint_option, action='append', default=[],
                   metavar='NAME=VALUE',
                   help=f"change a setting of the joint filter (research; repeatable): "
                        f"{', '.join(JOINT_OPTIONS)}")
    p.add_argument('--json', type=Path, default=Path('localization_study.json'),
                   metavar='PATH', help='where to write the result')
    p.add_argument('--plot', type=Path, default=Path('localization_study.png'),
                   metavar='PATH', help='where to write the fan plot')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    return p


def main(argv: Optional[List[str]] = None) -> int:
    """Run the study from the command line; return the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.variant == 'joint' and (args.eq4 != 'literal' or args.eq4_unit != 'm'):
        parser.error('--eq4 and --eq4-unit choose a reading of the paper variant: use them '
                     'with --variant paper')
    cfg = StudyConfig(args.agents, args.runs, args.steps, args.seed, args.anchor,
                      args.variant, args.eq4, args.eq4_unit, args.noise_reading, args.motion,
                      args.baselines, args.max_peers, dict(args.joint_option), args.start)
    try:
        result, curves = run_study(cfg, progress=not args.no_progress)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + '\n', encoding='utf-8')
        plot_study(result, curves, args.plot)
    except OSError as exc:
        parser.error(f'cannot write the output: {exc}')
    last = str(result['steps'])
    k = '1000' if '1000' in result['mean_error_mm'] else last
    line = [f"{result['variant']}: {result['mean_error_mm'][k]:.1f} mm at step {k}"]
    for name, b in result['baselines'].items():
        line.append(f"{name} {b['mean_error_mm'][k]:.1f}")
    print(f"{'; '.join(line)} (the paper: 8 mm at 1000); {result['diverged_runs']} of "
          f"{result['runs']} runs diverged; {result['wall_s']:.1f} s")
    return 0


if __name__ == '__main__':
    sys.exit(main())
