"""Every Table III names what made it: the commit, the model files by content, the settings."""

from __future__ import annotations

import json

from proxmap_ros.nav.experiment import non_default_settings, provenance, run_experiment
from proxmap_ros.nav.methods import METHODS, model_file
from proxmap_ros.nav.params import NavParams, with_params
from proxmap_ros.resources import file_sha256


def test_the_settings_that_differ_from_the_defaults_are_listed_and_only_those():
    assert non_default_settings(NavParams()) == {}
    params = with_params(NavParams(), memory_time=4.0, **{"mapping.fill_abstentions": True})
    assert non_default_settings(params) == {"memory_time": 4.0, "mapping.fill_abstentions": True}


def test_a_table_names_its_commit_model_hashes_and_settings(tmp_path):
    params = with_params(NavParams(), **{"law.min_scale": 0.3})
    doc = run_experiment(
        ["baseline", "proxmap"], "living", 1, tmp_path, params=params, progress=False, figures=0
    )
    made = doc["made_with"]
    model = METHODS["proxmap"].model
    assert made["models_sha256"] == {model: file_sha256(model_file(model))}
    assert made["non_default_settings"] == {"law.min_scale": 0.3}
    assert made["commit"]
    md = (tmp_path / "results.md").read_text()
    assert f"`{model}` {made['models_sha256'][model][:16]}" in md
    assert "`law.min_scale=0.3`" in md and made["commit"] in md
    assert json.loads((tmp_path / "results.json").read_text())["made_with"] == made
    assert provenance(["baseline"], NavParams())["models_sha256"] == {}


def test_the_pool_workers_end_quietly_when_a_table_is_done():
    """Pool's closing SIGTERM must not meet the CLI's stop handler in the workers (a
    KeyboardInterrupt traceback per worker after a table, whenever one waits on the task lock):
    a forked worker initialised by the runner keeps SIGTERM's default and ignores SIGINT."""
    import multiprocessing
    import signal

    from proxmap_ros import shutdown
    from proxmap_ros.nav import experiment

    def child(out) -> None:
        experiment._init(NavParams(), [], set(), pooled=True)
        out.send((signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)))

    previous = {sig: signal.getsignal(sig) for sig in shutdown.STOP_SIGNALS}
    shutdown.install()  # what every CLI verb runs under
    try:
        ctx = multiprocessing.get_context("fork")
        ours, theirs = ctx.Pipe()
        proc = ctx.Process(target=child, args=(theirs,))
        proc.start()
        assert ours.poll(30), "the worker did not answer"
        term, interrupt = ours.recv()
        proc.join(10)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    assert term == signal.SIG_DFL and interrupt == signal.SIG_IGN
