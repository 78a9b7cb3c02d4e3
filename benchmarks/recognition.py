"""Recognition with exemplar libraries on data the library never saw, beside classifiers that
store more, novelty detection, and latency. Prints a table and writes
benchmarks/results/recognition.md.

- blocks: library from the embedded data set, new recordings from the generator (seeds 2-4);
- NATOPS: library from the NATOPS_TRAIN recordings, recognise NATOPS_TEST (needs `make natops`);
- LASA: leave one demonstration out per shape (7 folds: library from 6 demonstrations of every
  shape, recognise the 7th).

Accuracy: a recognised segment counts as right when its cluster's label (the most common true
label of the cluster's members) is its own. Beside the library (exemplars only, unsupervised)
two supervised references on the same DMP features: 1-nearest-neighbour over all training
segments, and the nearest class centroid. Novelty: one class left out of the library at a time;
how many of its test segments come back ``novel`` (detected) and how many of the known classes'
(false alarms). Latency: one recognition of one LASA-sized recording (1000 frames) after the
library is loaded, median of repeats.

    .venv/bin/python benchmarks/recognition.py [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

PROJECT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import write_results  # noqa: E402

from motion.data import blocks as blocks_generator  # noqa: E402
from motion.data.capture import Dataset  # noqa: E402
from motion.data.segmentation import SegmentationSettings, segment_dataset  # noqa: E402
from motion.library import library_from_dataset, load_library, recognize, save_library  # noqa: E402
from motion.models import MODEL_IDS  # noqa: E402
from motion.models.datasets import load_dataset  # noqa: E402
from motion.models.dmp.primitive import fit_dmp  # noqa: E402

RESULTS = PROJECT / "benchmarks" / "results" / "recognition.md"


def truth_of(dataset: Dataset) -> dict[str, str]:
    return {label.recording_id: label.label for label in dataset.labels}


def features(dataset: Dataset, n_basis: int = 10):
    segmentation = SegmentationSettings() if not dataset.presegmented else None
    segments = segment_dataset(dataset, segmentation or SegmentationSettings())
    return np.stack([fit_dmp(s.times, s.values, n_basis).feature_vector for s in segments]), [
        s.label for s in segments
    ]


def references(train: Dataset, test: Dataset) -> tuple[float, float]:
    """Accuracy of 1-NN and of the nearest class centroid on the DMP features."""
    x_train, y_train = features(train)
    x_test, y_test = features(test)
    distances = np.linalg.norm(x_test[:, None, :] - x_train[None, :, :], axis=2)
    nn = [y_train[i] for i in distances.argmin(axis=1)]
    classes = sorted(set(y_train))
    centroids = np.stack([x_train[[y == c for y in y_train]].mean(axis=0) for c in classes])
    nc = [classes[i] for i in np.linalg.norm(x_test[:, None] - centroids[None], axis=2).argmin(1)]
    return float(np.mean(np.array(nn) == np.array(y_test))), float(
        np.mean(np.array(nc) == np.array(y_test))
    )


def subset(dataset: Dataset, ids) -> Dataset:
    keep = set(ids)
    return replace(
        dataset,
        recordings=tuple(r for r in dataset.recordings if r.recording_id in keep),
        labels=tuple(label for label in dataset.labels if label.recording_id in keep),
    )


def library_accuracy(train: Dataset, test: Dataset, model: str):
    library = library_from_dataset(train, model)
    table = recognize(library, test.recordings)
    truth = truth_of(test)
    right = np.mean(
        [label == truth[r] for label, r in zip(table["label"], table["recording_id"], strict=True)]
    )
    return float(right), len(library.entries), float(table["novel"].mean()), len(table)


def novelty(train: Dataset, test: Dataset, model: str) -> tuple[float, float]:
    """Mean over classes left out of the library: share of their test segments flagged novel,
    and share of the other classes' test segments flagged novel."""
    truth_train, truth_test = truth_of(train), truth_of(test)
    detected, false_alarms = [], []
    for held in sorted(set(truth_train.values())):
        library = library_from_dataset(
            train, model, recording_ids=[r for r, c in truth_train.items() if c != held]
        )
        table = recognize(library, test.recordings)
        unseen = np.array([truth_test[r] == held for r in table["recording_id"]])
        detected.append(table["novel"][unseen].mean())
        false_alarms.append(table["novel"][~unseen].mean())
    return float(np.mean(detected)), float(np.mean(false_alarms))


def blocks_case(seeds):
    train = load_dataset(PROJECT / "data" / "blocks")
    recordings, labels = [], []
    for seed in seeds:
        new, new_labels = blocks_generator.generate(seed)
        recordings += [replace(r, recording_id=f"s{seed}_{r.recording_id}") for r in new]
        labels += [replace(x, recording_id=f"s{seed}_{x.recording_id}") for x in new_labels]
    test = replace(train, name="blocks-new", recordings=tuple(recordings), labels=tuple(labels))
    return train, [test]


def natops_case():
    data = load_dataset(PROJECT / "data" / "natops")
    ids = [r.recording_id for r in data.recordings]
    train = subset(data, [i for i in ids if "TRAIN" in i])
    test = subset(data, [i for i in ids if "TEST" in i])
    return train, [test]


def lasa_folds(quick: bool):
    data = load_dataset(PROJECT / "data" / "lasa")
    folds = []
    for demo in range(1, 3 if quick else 8):
        held = [r.recording_id for r in data.recordings if r.recording_id.endswith(f"_{demo}")]
        rest = [r.recording_id for r in data.recordings if r.recording_id not in held]
        folds.append((subset(data, rest), subset(data, held)))
    return folds


def latency(library_path: Path, recording, repeats: int = 30) -> float:
    library = load_library(library_path)
    recognize(library, [recording])  # compiled kernels loaded once
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        recognize(library, [recording])
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1000


def served_latency(library_path: Path, recording, repeats: int = 20) -> float:
    """Median ms of one POST /invocations (one recording) to ``mlflow models serve`` on
    127.0.0.1, the library registered in a throw-away SQLite store as the pipeline does."""
    import json
    import os
    import signal
    import socket
    import subprocess
    import tempfile
    import urllib.request

    from mlflow.tracking import MlflowClient

    sys.path.insert(0, str(PROJECT))
    from motion.library.serving import frame_table
    from resources.mlflow_tracking import MLflowTracking

    with tempfile.TemporaryDirectory() as folder:
        uri = f"sqlite:///{folder}/mlflow.db"
        client = MlflowClient(uri)
        experiment = client.create_experiment("benchmark", Path(folder, "art").as_uri())
        run_id = client.create_run(experiment).info.run_id
        MLflowTracking(tracking_uri=uri).log_library_model(
            run_id,
            library_file=library_path,
            registered_model_name="motion-benchmark",
            input_example=frame_table([recording]),
            dagster_run_id="benchmark",
        )
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        bin_dir = Path(sys.executable).parent  # mlflow serve starts uvicorn from PATH
        command = [str(bin_dir / "mlflow"), "models", "serve", "-m",
                   "models:/motion-benchmark/latest", "--env-manager", "local",
                   "-h", "127.0.0.1", "-p", str(port)]  # fmt: skip
        log = open(Path(folder, "serve.log"), "w")
        env = {**os.environ, "MLFLOW_TRACKING_URI": uri, "PATH": f"{bin_dir}:{os.environ['PATH']}"}
        server = subprocess.Popen(
            command, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
        try:
            deadline = time.monotonic() + 300
            while True:
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/ping", timeout=2):
                        break
                except OSError:
                    if time.monotonic() > deadline or server.poll() is not None:
                        raise RuntimeError(Path(folder, "serve.log").read_text()[-2000:]) from None
                    time.sleep(0.5)
            body = json.dumps({"dataframe_split": frame_table([recording]).to_dict("split")})
            request = urllib.request.Request(
                f"http://127.0.0.1:{port}/invocations",
                data=body.encode(),
                headers={"Content-Type": "application/json"},
            )
            times = []
            for _ in range(repeats + 1):
                start = time.perf_counter()
                with urllib.request.urlopen(request, timeout=60) as response:
                    response.read()
                times.append(time.perf_counter() - start)
        finally:
            if server.poll() is None:
                os.killpg(server.pid, signal.SIGTERM)
                server.wait(30)
            log.close()
    return statistics.median(times[1:]) * 1000  # the first request loads the kernels


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer seeds and LASA folds")
    parser.add_argument(
        "--model", action="append", choices=MODEL_IDS, help="only this model (repeatable)"
    )
    parser.add_argument(
        "--no-novelty", action="store_true", help="leave out the held-out-class novelty runs"
    )
    args = parser.parse_args(argv)
    models = args.model or list(MODEL_IDS)
    rows = [
        "| data | model | clusters | library acc. | 1-NN acc. | nearest centroid acc. | "
        "novel (known data) | held-out class novel | known flagged (held-out runs) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    cases = {"blocks": [blocks_case([2] if args.quick else [2, 3, 4])]}
    if (PROJECT / "data" / "natops" / "recordings").is_dir():
        cases["natops"] = [natops_case()]
    for name, case in cases.items():
        train, (test,) = case[0]
        nn, nc = references(train, test)
        for model in models:
            accuracy, k, novel, n = library_accuracy(train, test, model)
            detected, alarms = (np.nan, np.nan) if args.no_novelty else novelty(train, test, model)
            rows.append(
                f"| {name} ({n} test segments) | {model} | {k} | {accuracy:.3f} | {nn:.3f} | "
                f"{nc:.3f} | {novel:.3f} | {detected:.3f} | {alarms:.3f} |"
            )
            print(rows[-1], flush=True)
    folds = lasa_folds(args.quick)
    scores = [library_accuracy(train, test, "dmp") for train, test in folds]
    refs = [references(train, test) for train, test in folds]
    rows.append(
        f"| lasa (leave one demo out, {len(folds)} folds x 26) | dmp | "
        f"{np.mean([s[1] for s in scores]):.1f} | {np.mean([s[0] for s in scores]):.3f} | "
        f"{np.mean([r[0] for r in refs]):.3f} | {np.mean([r[1] for r in refs]):.3f} | "
        f"{np.mean([s[2] for s in scores]):.3f} | - | - |"
    )
    print(rows[-1], flush=True)

    lasa = load_dataset(PROJECT / "data" / "lasa")
    recording = lasa.recordings[0]
    folder = PROJECT / "benchmarks" / "results"
    latencies = []
    for model in ("dmp", "hmm"):
        path = save_library(library_from_dataset(lasa, model), folder / f"lasa-{model}.tmp")
        latencies.append(
            f"- latency, one LASA recording ({recording.n_frames} frames) with the LASA {model} "
            f"library loaded: median {latency(path, recording):.1f} ms"
        )
        if model == "dmp":
            latencies.append(
                f"- the same through `mlflow models serve` (one HTTP POST, JSON of 1000 frames, "
                f"on 127.0.0.1): median {served_latency(path, recording):.1f} ms"
            )
        path.unlink()
        print(*latencies[-2 if model == "dmp" else -1 :], sep="\n", flush=True)
    write_results(
        RESULTS,
        "Recognition with exemplar libraries",
        [
            "Library: AP exemplars only (unsupervised; a cluster's label is its members' most "
            "common label). 1-NN and nearest centroid: supervised references on the DMP "
            "features of all training segments. Novelty columns: threshold = 2 x the cluster's "
            "reach (motion.settings.NOVELTY_FACTOR); 'held-out class novel' and 'known flagged' "
            "are means over runs that each leave one class out of the library.",
            f"Run: {time.strftime('%Y-%m-%d %H:%M')}, {'--quick' if args.quick else 'full'}.",
        ],
        rows,
        latencies,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
