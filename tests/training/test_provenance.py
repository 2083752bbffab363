"""What made an artifact: the commit a process records is the one it started from."""


def test_provenance_keeps_the_commit_its_process_started_from(monkeypatch):
    """A long run pins its commit at the start: a commit made while it trains is not the code it ran."""
    import training.provenance as prov

    monkeypatch.setattr(prov, "_PINNED", None)
    monkeypatch.setattr(prov, "git_commit", lambda: "a" * 40)
    assert prov.pin_commit() == "a" * 40
    monkeypatch.setattr(prov, "git_commit", lambda: "b" * 40)  # the checkout moved on meanwhile
    assert prov.pin_commit() == "a" * 40 and prov.provenance()["commit"] == "a" * 40
    monkeypatch.setattr(prov, "_PINNED", None)  # a process that never pinned: the checkout's commit now
    assert prov.provenance()["commit"] == "b" * 40
