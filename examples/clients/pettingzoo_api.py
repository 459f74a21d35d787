"""PettingZoo's own test suite on the segmented-arm envs, at a couple of arm lengths.

Runs ``parallel_api_test`` on the ParallelEnv, ``api_test`` on the AEC env, ``max_cycles_test`` on the module,
``parallel_seed_test``/``seed_test``, ``state_test`` and ``render_test`` (``rgb_array`` through EGL; ``human``
warns and draws nothing without a display), for the default env (coordinator + segments) and for the
segments-only envs (``subgoal_source="random"`` and ``"ik"``). Segment observation spaces have some +-inf bounds, which
PettingZoo warns about; that is expected.

    python examples/clients/pettingzoo_api.py [--cycles 100] [--segments 1 3]
    make test-clients      # tests/clients/test_sb3_pettingzoo.py runs main() small
"""

from __future__ import annotations

import argparse
import functools
import warnings

from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

import segmented_arm_env as sae

CONFIGS = {
    "coordinator": {},
    "segments_only": {"subgoal_source": "random"},
    "segments_only_ik": {"subgoal_source": "ik"},
}


def run_suite(num_segments: int, cycles: int = 50, render: bool = True, **cfg) -> list[str]:
    """Every PettingZoo test on one configuration; returns the names of the tests that ran (each raises on failure)."""
    ran = []
    kw = dict(num_segments=num_segments, max_cycles=cycles, **cfg)
    parallel_api_test(sae.parallel_env(**kw), num_cycles=cycles)
    ran.append("parallel_api_test")
    api_test(sae.env(**kw), num_cycles=cycles)
    ran.append("api_test")
    parallel_seed_test(functools.partial(sae.parallel_env, **kw), num_cycles=cycles)
    ran.append("parallel_seed_test")
    seed_test(functools.partial(sae.env, **kw), num_cycles=cycles)
    ran.append("seed_test")
    state_test(sae.env(**kw), sae.parallel_env(**kw), num_cycles=min(cycles, 10))
    ran.append("state_test")
    if render:
        small = dict(kw, max_cycles=3, render_width=64, render_height=64)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # 'human' without a display: a warning, nothing drawn
            render_test(lambda render_mode=None: sae.env(render_mode=render_mode, **small))
        ran.append("render_test")
    return ran


def main(segments=(1, 3), cycles: int = 50, render: bool = True) -> dict:
    """The suite for each arm length and configuration, then ``max_cycles_test`` on the module (default env)."""
    results = {}
    for n in segments:
        for name, cfg in CONFIGS.items():
            results[(n, name)] = run_suite(n, cycles=cycles, render=render, **cfg)
            print(f"N={n} {name}: {', '.join(results[(n, name)])} passed")
    max_cycles_test(sae)  # builds sae.parallel_env(max_cycles=4) and sae.env(max_cycles=4)
    results["max_cycles_test"] = True
    print("max_cycles_test passed")
    return results


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--segments", type=int, nargs="+", default=[1, 3])
    p.add_argument("--cycles", type=int, default=100)
    p.add_argument("--no-render", action="store_true")
    a = p.parse_args()
    main(a.segments, a.cycles, not a.no_render)
