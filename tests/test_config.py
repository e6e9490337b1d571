"""conf/ is the single source of truth: params.yaml is its composition, and bad values fail
in one line naming the key."""

from __future__ import annotations

import pytest
from conftest import ROOT, run_pipeline_script

from aerofdc.config import PROFILES, ConfigError, compose, load_params, params_yaml, validate
from aerofdc.params import check_all


def test_committed_params_yaml_is_the_default_composition():
    committed = (ROOT / "params.yaml").read_text()
    assert committed == params_yaml("cpu"), "params.yaml drifted from conf/: run `make params`"


@pytest.mark.parametrize("profile", PROFILES)
def test_make_params_writes_what_dvc_exp_run_writes(profile, tmp_path):
    """One format: `dvc exp run -S profile=P`, with DVC's Hydra composition on as .dvc/config
    has it, writes params.yaml byte for byte as `make params` (params_yaml) does, so a
    workspace experiment of the cpu profile leaves the committed file unchanged."""
    from dvc.config import Config as DvcConfig
    from dvc.utils.hydra import compose_and_dump  # what `dvc exp run` calls

    hydra = DvcConfig(dvc_dir=str(ROOT / ".dvc"), validate=True)["hydra"]
    assert hydra["enabled"] and hydra["config_dir"] == "conf" and hydra["config_name"] == "config"
    out = tmp_path / "params.yaml"
    conf = str(ROOT / hydra["config_dir"])
    compose_and_dump(out, conf, None, hydra["config_name"], str(ROOT), [f"profile={profile}"])
    assert out.read_text() == params_yaml(profile)


@pytest.mark.parametrize("profile", PROFILES)
def test_every_profile_composes_and_validates(profile):
    cfg = check_all(validate(compose(profile)))
    assert cfg.profile == profile
    assert set(cfg.flights) == {"Y_lto", "B1_cruise", "B1_free", "B2_lto", "D_cruise"}


def test_paper_profile_keeps_table_1_durations():
    cfg = validate(compose("paper"))
    assert {n: f.duration_min for n, f in cfg.flights.items()} == {
        "Y_lto": 295,
        "B1_cruise": 151,
        "B1_free": 327,
        "B2_lto": 67,
        "D_cruise": 162,
    }
    assert cfg.aircraft["B2"].recorder_hz == 30 and cfg.aircraft["B1"].recorder_hz == 20


@pytest.mark.parametrize(
    "override, key",
    [
        ("flights.B1_cruise.pilot=robot", "flights.B1_cruise.pilot"),
        ("flights.Y_lto.aircraft=Z", "flights.Y_lto.aircraft"),
        ("aircraft.D.model=NoSuchPlane", "aircraft.D.model"),
        ("aircraft.Y.recorder_hz=7", "aircraft.Y.recorder_hz"),
        ("sdi.stride_s=-1", "sdi.stride_s"),
        ("sdi.stride_s=fast", "sdi.stride_s"),
        ("inject.min_duration_s=90", "inject.min_duration_s"),
        ("flights.D_cruise.turbulence.severity=9", "flights.D_cruise.turbulence.severity"),
        ("model.weights=imagenet", "model.weights"),  # smoke's width 1/8 cannot take them
        ("model.width=1.5", "model.width"),
        ("train.optimizer=rmsprop", "train.optimizer"),
        ("train.epochs=0", "train.epochs"),
        ("train.limit_batches=0", "train.limit_batches"),
        ("cv.splitter=stratified", "cv.splitter"),
        ("cv.fold=5", "cv.fold"),
        ("cv.folds=[0,7]", "cv.folds"),
        ("cv.val_fraction=1.0", "cv.val_fraction"),
        ("model.arch=resnet18", "model.arch"),
        ("model.dropout=1.0", "model.dropout"),
        ("train.scheduler=step", "train.scheduler"),
        ("train.warmup_fraction=1.5", "train.warmup_fraction"),
        ("train.label_smoothing=-0.1", "train.label_smoothing"),
        ("tune.worker=-1", "tune.worker"),
        ("train.strategy=fsdp", "train.strategy"),
        ("train.devices=0", "train.devices"),
        ("train.devices=many", "train.devices"),
        ("train.num_nodes=0", "train.num_nodes"),
    ],
)
def test_bad_values_name_their_key(override, key):
    with pytest.raises(ConfigError, match=f"^{key}: "):
        check_all(validate(compose("smoke", [override])))


def test_an_extra_tuning_worker_with_a_fixed_ratio_is_refused():
    with pytest.raises(ConfigError, match="^tune.worker: worker 1 only runs tuning trials"):
        validate(compose("smoke", ["tune.worker=1", "prune.ratio=0.5"]))


def test_augment_group_picks_one_method_and_cv_fold_narrows_the_folds():
    cfg = validate(compose("cpu", ["augment=lr_flip_tile", "cv.fold=3"]))
    assert cfg.augment.methods == ["lr_flip_tile"] and cfg.folds_to_run() == [3]
    assert validate(compose("smoke")).folds_to_run() == [0, 1]


def test_dvc_matrix_overrides_apply_to_a_params_file(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text(params_yaml("smoke"))
    cfg = load_params(path, ["augment.methods=[all_flip]", "cv.fold=1"])
    assert cfg.augment.methods == ["all_flip"] and cfg.folds_to_run() == [1]
    with pytest.raises(ConfigError, match="^cv.fould: not a key"):
        load_params(path, ["cv.fould=1"])


def test_a_flight_shorter_than_the_window_is_refused():
    with pytest.raises(
        ConfigError, match="flights.B1_cruise.duration_min: .*shorter than the 30 s SDI window"
    ):
        # 24 s: longer than a 20 s fault block (config's own check), shorter than the window (sdi's)
        check_all(
            validate(
                compose(
                    "smoke",
                    [
                        "flights.B1_cruise.duration_min=0.4",
                        "inject.block_s=20",
                        "inject.min_duration_s=5",
                    ],
                )
            )
        )


def test_the_window_is_not_a_setting(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text(params_yaml("smoke"))
    with pytest.raises(ConfigError, match="^sdi.window_s: not a key"):
        load_params(path, ["sdi.window_s=40"])


def test_unknown_key_in_params_file_is_refused(tmp_path):
    text = params_yaml("smoke").replace("sdi:\n", "sdi:\n  strid_s: 1.0\n")
    with pytest.raises(ConfigError, match=r"^sdi\.strid_s: "):
        from omegaconf import OmegaConf

        validate(OmegaConf.create(text))


def test_a_config_that_is_a_list_is_refused_in_one_line(tmp_path):
    # once a TypeError from ListConfig.pop and an OmegaConf merge error, not ConfigError
    from omegaconf import OmegaConf

    with pytest.raises(ConfigError, match="^config: a mapping of sections expected, got a list$"):
        validate(OmegaConf.create("[1, 2]"))
    path = tmp_path / "params.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="params.yaml: a mapping of sections expected"):
        load_params(path)


def test_stage_reports_a_bad_value_in_one_line_and_exits_2(tmp_path):
    done = run_pipeline_script("stack", "sdi.min_fault_s=45", cwd=tmp_path)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert lines == [lines[-1]] and lines[0].startswith("stack: error: sdi.min_fault_s: "), (
        done.stderr
    )
    assert not (tmp_path / "data").exists()


def test_reads_are_recorded_by_setting_and_a_pickled_section_counts_whole():
    import pickle

    from aerofdc.config import recorded_reads, schema_leaves, tracked

    cfg = validate(compose("smoke"))
    with recorded_reads(cfg) as reads:
        assert cfg.train.lr > 0
        cfg.folds_to_run()
        pickle.dumps(cfg.simulate.envelope)
        tracked(cfg.model)
    envelope = {k for k in schema_leaves() if k.startswith("simulate.envelope.")}
    model = {k for k in schema_leaves() if k.startswith("model.")}
    assert reads == {"train.lr", "cv.fold", "cv.folds"} | envelope | model
    assert type(cfg.train).__getattribute__ is object.__getattribute__  # restored


def test_runtime_settings_are_marked_once_and_left_out_of_tracked():
    from aerofdc.config import schema_leaves, tracked

    runtime = {k for k, rt in schema_leaves().items() if rt}
    assert {"runtime.threads", "runtime.accelerator", "runtime.eval_batch_size"} <= runtime
    assert {"simulate.workers", "tune.storage", "tune.worker", "paths.data"} <= runtime
    assert "train.lr" not in runtime and "train.precision" not in runtime
    train = tracked(validate(compose("smoke")).train)
    assert "threads" not in train and "lr" in train
