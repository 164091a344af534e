"""The SUMO dataset cache key holds every input that changes the data (scenario, code...)."""

from dataclasses import replace

from lc_predictor.estimation.estimator import EstimatorConfig
from lc_predictor.model import sources
from lc_predictor.model.dataset import build_windows, dataset_key, WindowDataset
from lc_predictor.model.features import layout_features
from lc_predictor.model.synthetic import synthetic_scene
from lc_predictor.traffic.sumo_scenario import ScenarioConfig
import pytest


def _key(**kwargs) -> str:
    return dataset_key(None, sources.sumo_dataset_settings(2.0, 1, 'P_C', **kwargs))


def test_sumo_key_changes_with_every_data_input():
    base = _key()
    assert _key() == base
    assert _key(scenario=ScenarioConfig()) == base  # the default, spelled out
    # minutes and seed of the run win over those of a passed scenario
    assert _key(scenario=ScenarioConfig(minutes=30.0, seed=9)) == base
    changed = {
        'lateral_model': _key(scenario=replace(ScenarioConfig(), lateral_model='sublane')),
        'driver eagerness': _key(scenario=replace(ScenarioConfig(), speed_gain_eagerness=1.0)),
        'demand': _key(scenario=replace(ScenarioConfig(), lane_flow_high_vph=1500.0)),
        'estimator': _key(estimator_config=EstimatorConfig(generations=7)),
        'input mode': _key(input_mode='as-recorded'),
        'stride': _key(lk_stride=5),
        'seed': dataset_key(None, sources.sumo_dataset_settings(2.0, 2, 'P_C')),
    }
    assert base not in changed.values()
    assert len(set(changed.values())) == len(changed)


def test_default_estimator_is_resolved_into_the_key(monkeypatch):
    """A changed estimator default (not only an explicit config) changes the key."""
    base = _key()
    monkeypatch.setattr(sources, 'estimator_key', lambda config: {'politeness': 0.5})
    assert _key() != base


def test_code_fingerprint_is_in_the_key(monkeypatch, tmp_path):
    """Editing a file of the data path (e.g. the estimator) changes the fingerprint and key."""
    base = _key()
    copy = tmp_path / 'lc_predictor'
    for entry in sources.DATA_CODE:
        source = sources.PACKAGE_DIR / entry
        for path in sorted(source.rglob('*.py')) if source.is_dir() else [source]:
            target = copy / path.relative_to(sources.PACKAGE_DIR)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(path.read_bytes())
    monkeypatch.setattr(sources, 'PACKAGE_DIR', copy)
    sources.data_code_version.cache_clear()
    try:
        assert _key() == base  # same bytes, same key
        estimator = copy / 'estimation' / 'estimator.py'
        estimator.write_text(estimator.read_text() + '\nCHANGED = 1\n')
        sources.data_code_version.cache_clear()
        assert _key() != base
    finally:
        sources.data_code_version.cache_clear()


def test_dataset_from_sumo_rebuilds_for_another_lateral_model(monkeypatch, tmp_path):
    """The builder itself: a cached lc2013 run is not served for a sublane request."""
    monkeypatch.setenv('LC_PREDICTOR_CACHE', str(tmp_path))
    simulated = []
    scene = synthetic_scene(6, 60, seed=2)

    def fake_traffic(minutes, seed, input_mode, scenario):
        simulated.append(sources.sumo_scenario(minutes, seed, scenario).lateral_model)
        return 'traffic'

    def fake_pipeline(traj, lane_count, layout, **kwargs):
        assert traj == 'traffic'
        return build_windows(scene.nbh, scene.characteristics, scene.label,
                             scene.time_to_lane_change, layout_features(layout),
                             description=kwargs['description'])

    monkeypatch.setattr(sources, 'dataset_from_trajectories', fake_pipeline)
    monkeypatch.setattr(sources, 'sumo_traffic', fake_traffic)
    sublane = replace(ScenarioConfig(), lateral_model='sublane')
    first = sources.dataset_from_sumo(1.0, 3, 'P_A', progress=False)
    again = sources.dataset_from_sumo(1.0, 3, 'P_A', progress=False)
    other = sources.dataset_from_sumo(1.0, 3, 'P_A', progress=False, scenario=sublane)
    assert simulated == ['lc2013', 'sublane']
    assert isinstance(again, WindowDataset) and len(again) == len(first)
    assert other.description['lateral_model'] == 'sublane'


@pytest.mark.parametrize('entry', sources.DATA_CODE)
def test_fingerprinted_code_exists(entry):
    """A renamed module must not silently drop out of the fingerprint."""
    assert (sources.PACKAGE_DIR / entry).exists()
