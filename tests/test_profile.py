import time

from hgjax import profile


def test_parts_add_up_and_nest(monkeypatch):
    monkeypatch.setattr(profile, "_parts", None)
    with profile.part("ignored"):
        pass
    assert profile.parts() == {}  # nothing kept before start
    profile.start()
    with profile.part("report"):
        with profile.part("report/figures"):
            time.sleep(0.01)
    profile.add("report/figures", 0.5)
    parts = profile.parts()
    assert list(parts) == ["report", "report/figures"]
    assert parts["report/figures"] >= 0.51
    assert parts["report"] >= 0.01
    lines = profile.table(total=2.0).splitlines()
    assert lines[0].startswith("report") and lines[1].startswith("  figures")
    assert lines[-1].startswith("total") and lines[-1].endswith("2.000 s")
