"""What the assets report: the MLflow record and metadata of a clustering run, the plots, and
the rendering of docs/results.md."""
