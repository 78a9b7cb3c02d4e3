"""Dagster resources (the MLflow tracking client, the store of AP messages), the cross-process
locks they use, and the paths the project reads and writes."""
