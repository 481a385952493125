import time

from hgjax import profile


def test_parts_add_up_and_nest(monkeypatch):
    monkeypatch.setattr(profile, "_parts", None)
    monkeypatch.setattr(profile, "_marks", {})
    with profile.part("ignored"):
        pass
    profile.mark("ignored")
    assert profile.parts() == {} and profile.marks() == {}  # nothing kept before start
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


def test_a_mark_keeps_its_first_moment(monkeypatch):
    monkeypatch.setattr(profile, "_parts", {})
    monkeypatch.setattr(profile, "_marks", {})
    before = profile.since_import()
    profile.mark("first trial")
    time.sleep(0.01)
    profile.mark("first trial")
    (at,) = profile.marks().values()
    assert before <= at < before + 0.01
    assert profile.table().splitlines() == [f"first trial at  {at:8.3f} s"]
