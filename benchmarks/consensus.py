"""The models' consensus (the model_consensus asset) on the seven shared data sets: its groups
without labels, its tree cut at the true K, and whether it beats the headline model's answer
(issue 48).

The consensus is evidence accumulation (Fred & Jain 2005) over every configured model's
preference sweep (:func:`motion.ap.label_free.model_consensus`), cut where its average-linkage
tree lives longest. Two forms are measured: ``by width`` (AP's partition at every
grid point of every sweep, so a level counts as often as it is wide) and ``by level`` (one
partition per stable level: the form of benchmarks/label_free.py, whose consensus numbers were
measured in the session before this benchmark was written).

The rule, stated before this ran (2026-12-24), in the form of issue 48's rule 2 (issue 36's
headline rule):

- per set, the consensus scores (ARI at its own cut + ARI of its tree cut at the true K) / 2,
  the models (ARI at their default + AP at the true K) / 2 as in label_free.md;
- it qualifies when on no set it is more than HEADLINE_MARGIN (0.05) below dmp;
- it is the better label-free answer than the headline model's when it qualifies and its mean
  is above the headline's mean.

Which form the asset uses (added after a trial run on blocks and LASA multi, before the
other five sets ran): the form that qualifies with the higher mean score; when neither
qualifies, the higher mean score, and the consensus stays an answer beside the headline's.

Issue 48's own target is shown beside it: on no set more than 0.05 below the headline's ARI at
the median. The models' rows come from benchmarks/results/label_free.csv (not measured again);
the fits and sweeps here are the same library calls with the same settings as there.

    .venv/bin/python benchmarks/consensus.py [--datasets natops,gunpoint] [--cache DIR]

Writes benchmarks/results/consensus.md and consensus.csv.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(ROOT))
from common import write_results  # noqa: E402
from label_free import (  # noqa: E402
    DATASETS,
    RESULTS,
    dataset_folder,
    parsed,
    shared_sets_parser,
    similarities,
)

from motion.ap.label_free import model_consensus  # noqa: E402
from motion.ap.sweep import sweep_preferences  # noqa: E402
from motion.data.metrics import scores  # noqa: E402
from motion.models import MODEL_IDS  # noqa: E402
from motion.models.datasets import load_dataset  # noqa: E402
from motion.settings import HEADLINE_MARGIN, HEADLINE_MODEL, SWEEP_POINTS, APSettings  # noqa: E402
from reports.verdicts import label_free_headline, label_free_rule  # noqa: E402

OUT = Path(__file__).parent / "results" / "consensus.md"
FORMS = {"by width": True, "by level": False}


def measure(name: str, folder: Path) -> list[dict]:
    """One data set's rows: each form of the consensus at its own cut and at the true K."""
    dataset = load_dataset(folder)
    truth, found = similarities(dataset)
    k_true = len(np.unique(truth))
    options = APSettings().options()
    began = time.perf_counter()
    sweeps = {
        model: sweep_preferences(found[model][0], SWEEP_POINTS, truth, **options)
        for model in MODEL_IDS
    }
    swept = time.perf_counter() - began
    rows = []
    for form, by_width in FORMS.items():
        start = time.perf_counter()
        result = model_consensus(sweeps, by_width=by_width)
        rows.append(
            {
                "dataset": name,
                "form": form,
                "true K": k_true,
                "partitions": result.n_partitions,
                "K": result.n_clusters,
                "ARI": scores(result.labels, truth)["ari"],
                "ARI at true K": scores(result.cut(k_true), truth)["ari"],
                "lifetime": float(result.lifetimes["lifetime"].iloc[0]),
                "next level": int(result.lifetimes["n_clusters"].iloc[1]),
                "seconds": time.perf_counter() - start,
                "sweep seconds": swept,
            }
        )
    return rows


def rule(consensus: pd.DataFrame, models: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """The stated rule: per set, the scores of the consensus (each form), dmp and the headline,
    and the headline's ARI at the median; the verdict lines."""
    verdict = label_free_rule(models)
    headline = label_free_headline(models, verdict).set_index("model")
    sets = [s for s in DATASETS if s in set(consensus["dataset"])]
    median = models[(models["model"] == HEADLINE_MODEL) & (models["criterion"] == "median")]
    median = median.set_index("dataset")["ARI"]
    table = pd.DataFrame(index=sets)
    table["dmp score"] = headline.loc["dmp", sets].astype(float)
    table[f"{HEADLINE_MODEL} score"] = headline.loc[HEADLINE_MODEL, sets].astype(float)
    table[f"{HEADLINE_MODEL} at median"] = median.reindex(sets)
    lines, means = [], {}
    for form in FORMS:
        mine = consensus[consensus["form"] == form].set_index("dataset").reindex(sets)
        score = (mine["ARI"] + mine["ARI at true K"]) / 2
        table[f"consensus {form}"] = mine["ARI"]
        table[f"consensus {form} score"] = score
        worst = float((score - table["dmp score"]).min())
        below_median = float((mine["ARI"] - table[f"{HEADLINE_MODEL} at median"]).min())
        qualifies = worst >= -HEADLINE_MARGIN - 1e-12
        wins = qualifies and score.mean() > headline.loc[HEADLINE_MODEL, "mean"]
        means[form] = (qualifies, float(score.mean()))
        lines.append(
            f"- consensus {form}: mean score {score.mean():.3f} against {HEADLINE_MODEL}'s "
            f"{headline.loc[HEADLINE_MODEL, 'mean']:.3f}; worst against dmp {worst:+.3f} "
            f"({'qualifies' if qualifies else 'does not qualify'}); "
            f"{'**better than the headline by the rule**' if wins else 'not better by the rule'}"
            f". Worst against {HEADLINE_MODEL} at the median (issue 48's target, -0.05): "
            f"{below_median:+.3f}."
        )
    chosen = max(means, key=lambda form: means[form])  # qualifying first, then the mean
    lines.append(
        f"- The form the asset uses, by the rule: **{chosen}** "
        f"(motion.settings.CONSENSUS_BY_WIDTH = {FORMS[chosen]})."
    )
    return table.reset_index(names="dataset"), lines


def main() -> None:
    args = parsed(shared_sets_parser(__doc__.splitlines()[0]))
    started = time.perf_counter()
    rows = []
    for name in args.datasets.split(","):
        began = time.perf_counter()
        rows += measure(name, dataset_folder(name, args.cache))
        print(f"{name}: {time.perf_counter() - began:.0f} s", flush=True)
    consensus = pd.DataFrame(rows)
    consensus.to_csv(OUT.with_suffix(".csv"), index=False)
    models = pd.read_csv(RESULTS.with_suffix(".csv"))
    models = models[models["model"] != "consensus partition"]
    table, verdict = rule(consensus, models)
    notes = [
        f"One run of `benchmarks/consensus.py` ({time.perf_counter() - started:.0f} s here, "
        "2-core machine). The rule (stated in the script before it ran): per set (ARI at the "
        "consensus's cut + ARI of its tree cut at the true K) / 2 against the models' (ARI at "
        "the default + AP at the true K) / 2 of label_free.csv; qualifies: never more than "
        f"{HEADLINE_MARGIN} below dmp; better than the headline ({HEADLINE_MODEL}): qualifies "
        "with the higher mean.",
    ]
    shown = consensus.drop(columns=["sweep seconds"])
    body = ["## The consensus on every set", "", shown.to_markdown(index=False, floatfmt=".3f")]
    body += ["", "## The rule", "", table.to_markdown(index=False, floatfmt=".3f"), "", *verdict]
    write_results(OUT, "The models' consensus: a label-free answer across models", notes, body)


if __name__ == "__main__":
    main()
