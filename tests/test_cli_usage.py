"""CLI usage errors, in-process: each bad argument is refused in one line with exit status 2 before any model is
built (a build would take seconds; these must print at once)."""

import pytest

from exo_gym import cli
from exo_gym.model import build


@pytest.fixture
def no_build(monkeypatch):
    """Any model build fails the test: a usage error must be refused before one."""

    def refuse(*a, **k):
        raise AssertionError("a model was built before the usage error was reported")

    import exo_gym.model_cache as model_cache  # imported before the patch: it binds build_model at import

    monkeypatch.setattr(build, "build_model", refuse)
    monkeypatch.setattr(model_cache, "build_model", refuse)


CASES = [
    (["evaluate", "--recovery", "1.5"], "recovery=1.5"),
    (["evaluate", "--recovery", "-0.1"], "recovery=-0.1"),
    (["evaluate", "--controller", "bogus"], "controller='bogus'"),
    (["evaluate", "--controller", ""], "controller=''"),
    (["evaluate", "--controller", "missing_agent.zip"], "does not exist"),
    (["evaluate", "--episodes", "0"], "episodes=0"),
    (["evaluate", "--seed", "-1"], "seed=-1"),
    (["evaluate", "--patients", "-1"], "patients=-1"),
    (["evaluate", "--population", "nope"], "population='nope'"),
    (["evaluate", "--tier", "deployable", "--controller", "cmc_oracle"], "controller='cmc_oracle' is an analysis (oracle)"),
    (["evaluate", "--env", "exo_gym/Nope-v0"], "Nope-v0"),
    (["view", "--env", "exo_gym/Nope-v0", "--save", "out.rrd"], "Nope-v0"),
    (["train", "--env", "exo_gym/Nope-v0"], "Nope-v0"),
    (["sweep", "missing.yaml"], "missing.yaml"),
    (["experiment", "missing.yaml"], "missing.yaml"),
]


CASES = [c for c in CASES if c[1] is not None]


@pytest.mark.parametrize("argv,names", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_usage_errors_are_one_line_and_exit_2_before_any_build(argv, names, no_build, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("exo-gym: error: ") and err.count("\n") == 1 and names in err, err
    assert not any(tmp_path.iterdir())  # nothing written
