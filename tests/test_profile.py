import time

from hgjax import profile


def test_parts_add_up_and_nest(monkeypatch):
    monkeypatch.setattr(profile, "_parts", None)
    monkeypatch.setattr(profile, "_marks", {})
    monkeypatch.setattr(profile, "_before", None)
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
    monkeypatch.setattr(profile, "_before", None)
    before = profile.since_import()
    profile.mark("first trial")
    time.sleep(0.01)
    profile.mark("first trial")
    (at,) = profile.marks().values()
    assert before <= at < before + 0.01
    assert profile.table().splitlines()[1:] == [f"first trial at  {at:8.3f} s"]


def test_the_table_says_what_came_before_the_first_mark(monkeypatch):
    monkeypatch.setattr(profile, "_parts", {})
    monkeypatch.setattr(profile, "_marks", {})
    monkeypatch.setattr(profile, "_before", None)
    profile.add("import", 1.0)
    profile.add("trace", 0.25)
    profile.mark("first trial")
    profile.add("import", 2.0)  # the imports after it
    profile.add("sweep", 0.5)
    assert profile.before() == {"import": 1.0, "trace": 0.25}
    lines = profile.table(total=4.0).splitlines()
    assert lines[0].split() == ["all", "before", "first", "trial"]
    assert lines[1].split() == ["import", "3.000", "s", "1.000", "s"]
    assert lines[2].split() == ["trace", "0.250", "s", "0.250", "s"]
    assert lines[3].split() == ["sweep", "0.500", "s", "0.000", "s"]
    assert lines[4].split()[:3] == ["first", "trial", "at"] and len(lines[4].split()) == 5
    assert lines[5].split() == ["total", "4.000", "s"]
