"""``ddc._paths``: the checkout's commit recorded with results."""
def test_git_commit_names_this_checkout_or_nothing(tmp_path, monkeypatch):
    import subprocess

    from ddc import _paths

    head = subprocess.run(["git", "rev-parse", "--short=7", "HEAD"], cwd=_paths.ROOT, capture_output=True,
                          text=True).stdout.strip()
    c = _paths.git_commit()
    if head:  # a checkout (CI's clean clone): the commit, with -dirty only for a modified tree
        assert c.split("-")[0] == head
    monkeypatch.setattr(_paths, "ROOT", tmp_path)  # an installed copy, no .git of its own
    assert _paths.git_commit() is None
