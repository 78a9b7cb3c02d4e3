"""Where things are written: a run on another data root never touches the committed report."""

from resources.paths import PROJECT_DIR, docs_dir


def test_report_goes_beside_another_data_root(tmp_path, monkeypatch):
    monkeypatch.delenv("MOTION_DOCS_DIR", raising=False)
    monkeypatch.setenv("MOTION_DATA_DIR", str(tmp_path))
    assert docs_dir() == tmp_path.resolve() / "report"


def test_the_embedded_data_root_writes_the_committed_report(monkeypatch):
    monkeypatch.delenv("MOTION_DOCS_DIR", raising=False)
    monkeypatch.delenv("MOTION_DATA_DIR", raising=False)
    assert docs_dir() == PROJECT_DIR / "docs"
    monkeypatch.setenv("MOTION_DATA_DIR", str(PROJECT_DIR / "data"))
    assert docs_dir() == PROJECT_DIR / "docs"


def test_motion_docs_dir_wins(tmp_path, monkeypatch):
    monkeypatch.setenv("MOTION_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("MOTION_DOCS_DIR", str(tmp_path / "elsewhere"))
    assert docs_dir() == tmp_path / "elsewhere"


def test_the_mlflow_write_lock_is_one_per_store(tmp_path):
    from resources.mlflow_tracking import MLflowTracking

    one = MLflowTracking(tracking_uri=f"sqlite:///{tmp_path / 'a.db'}")
    same = MLflowTracking(tracking_uri=f"sqlite:///{tmp_path / 'a.db'}")
    other = MLflowTracking(tracking_uri=f"sqlite:///{tmp_path / 'b.db'}")
    assert one.lock_name() == same.lock_name() != other.lock_name()
