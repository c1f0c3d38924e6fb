"""The software provenance every dataset records: git is asked once per process, not per dataset."""

from __future__ import annotations

import subprocess

from dhcvt.datasets import dataset as D


def test_git_is_asked_once_per_process_and_each_caller_gets_its_own_dict(monkeypatch):
    calls: list[list[str]] = []
    real_run = subprocess.run

    def counting_run(args, *a, **k):
        calls.append(list(args))
        return real_run(args, *a, **k)

    monkeypatch.setattr(subprocess, "run", counting_run)
    D._git_state.cache_clear()
    try:
        first = D.software_provenance()
        n_first = len(calls)
        second = D.software_provenance()
    finally:
        D._git_state.cache_clear()
    assert 1 <= n_first <= 2 and all(c[0] == "git" for c in calls)  # rev-parse, then status in a work tree
    assert len(calls) == n_first  # the second dataset asks nobody
    assert first == second and first is not second
    first["git_commit"] = "changed by a caller"
    assert D.software_provenance()["git_commit"] == second["git_commit"]
