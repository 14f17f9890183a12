"""The old home of ``exo-gym bench``'s code, kept for ``from exo_gym.bench import ...`` (the README's example):
everything lives in :mod:`exo_gym.experiments.bench` (it drives the experiments' training, so it sits with them)."""

from exo_gym.experiments.bench import (  # noqa: F401
    bench_cmc,
    bench_env,
    bench_logging,
    bench_pruning,
    bench_training,
    bench_vector,
    bench_vs_myosuite,
    format_report,
    goals,
    main_json,
    run_bench,
)

__all__ = ["bench_cmc", "bench_env", "bench_logging", "bench_pruning", "bench_training", "bench_vector",
           "bench_vs_myosuite", "format_report", "goals", "main_json", "run_bench"]
