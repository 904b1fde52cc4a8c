"""The provenance of a run: the commit of the code the process runs, read once."""

from online_gpis.experiments import provenance


def test_git_sha_is_the_code_this_process_imported(monkeypatch):
    first = provenance.git_sha()
    assert first is None or len(first.removesuffix("-dirty")) == 40
    # the checkout moves on under a running sweep: the process still runs what it imported
    monkeypatch.setattr(provenance, "_read_git_sha", lambda: "f" * 40)
    assert provenance.git_sha() == first
    provenance.git_sha.cache_clear()  # a fresh process reads it again
    assert provenance.git_sha() == "f" * 40
    provenance.git_sha.cache_clear()


def test_versions_name_the_packages():
    v = provenance.versions()
    assert v["torch"] and v["numpy"] and "python" in v
