"""Issue 50: `make install` compiles every numba kernel once (motion.kernels.compile_kernels); a
new process then loads each of them from numba's on-disk cache instead of compiling it again."""

import json
import subprocess
import sys

from tests.conftest import PROJECT_DIR

# every module of the library with numba kernels, and sktime's MiniRocket kernels
KERNEL_MODULES = [
    "motion.ap._kernels",
    "motion.models.dmp._kernels",
    "motion.models.hmm._kernels",
    "sktime.transformations.rocket._minirocket_multi_numba",
]

# after compile_kernels, each numba kernel of those modules: [signatures loaded from the cache,
# compilations]
REPORT = f"""
import importlib, json
from numba.core.registry import CPUDispatcher
from motion.kernels import compile_kernels
compile_kernels("data/blocks")
counts = {{}}
for name in {KERNEL_MODULES!r}:
    module = importlib.import_module(name)
    for attribute, kernel in vars(module).items():
        if isinstance(kernel, CPUDispatcher):
            if kernel.targetoptions.get("inline", "never") == "always":
                continue  # compiled into its callers, never called on its own
            counts[name + "." + attribute] = [
                len(kernel.stats.cache_hits), sum(kernel.stats.cache_misses.values())
            ]
print(json.dumps(counts))
"""


def test_every_kernel_compiled_once_is_loaded_from_numbas_cache_by_a_new_process():
    run = [sys.executable, "-c", REPORT]
    first = subprocess.run(run, cwd=PROJECT_DIR, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    second = subprocess.run(run, cwd=PROJECT_DIR, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stderr[-3000:]
    counts = json.loads(second.stdout.splitlines()[-1])
    # the project's kernels and MiniRocket's two that the features call
    assert {
        "motion.ap._kernels.dense_responsibilities",
        "motion.ap._kernels.columns_availabilities",
        "motion.models.dmp._kernels.integrate_rollout",
        "motion.models.hmm._kernels.forward_log_likelihoods",
        "sktime.transformations.rocket._minirocket_multi_numba._transform_multi",
    } <= set(counts)
    project = {name: c for name, c in counts.items() if name.startswith("motion.")}
    assert all(loaded >= 1 and misses == 0 for loaded, misses in project.values()), project
    # AP's kernels for both message types: float64, and float32 (what make run's larger sets use)
    ap = {name: c for name, c in project.items() if name.startswith("motion.ap.")}
    assert all(loaded == 2 for loaded, _ in ap.values()), ap
    rocket = {name: c for name, c in counts.items() if "minirocket" in name}
    assert all(misses == 0 for _, misses in rocket.values()), rocket
    for kernel in ("_fit_biases_multi", "_transform_multi"):  # what the rocket features call
        assert rocket[f"{KERNEL_MODULES[-1]}.{kernel}"][0] >= 1, rocket
