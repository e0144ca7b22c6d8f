"""config/foxglove_layout.json: a Foxglove layout of what ``relloc view`` streams, installed.

The layout is in the format the Foxglove app exports and imports (configById, layout): its
panels are the ones its layout tree places, its 3D panel shows the estimate, the ellipse and
the truth in the local frame, and its plots refer to fields the view's channels carry.
"""
import contextlib
import json
import os
from pathlib import Path
import runpy
from unittest import mock

import numpy as np
from relloc_ros.eval import view

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = json.loads((ROOT / 'config' / 'foxglove_layout.json').read_text())


def placed(tree):
    """Return the panel ids a layout tree places."""
    if isinstance(tree, str):
        return [tree]
    return placed(tree['first']) + placed(tree['second'])


def test_every_panel_is_placed_and_configured():
    ids = placed(LAYOUT['layout'])
    assert sorted(ids) == sorted(LAYOUT['configById'])
    assert {i.partition('!')[0] for i in ids} == {'3D', 'Plot'}


def test_the_3d_panel_shows_estimate_ellipse_and_truth_in_the_local_frame():
    (config,) = [c for i, c in LAYOUT['configById'].items() if i.startswith('3D!')]
    assert config['followTf'] == 'base_link'
    topics = {t for t, s in config['topics'].items() if s['visible']}
    assert {view.ESTIMATE_CHANNEL, view.ELLIPSE_CHANNEL, view.TRUTH_CHANNEL} <= topics
    assert topics <= set(view.CHANNELS)


def test_the_plots_refer_to_fields_the_view_streams():
    cov = np.diag([0.04, 0.01, 0.01, 0.09])
    fields = {view.ERRORS_CHANNEL: set(view.StateError(0, np.zeros(4), np.zeros(4)).as_dict()),
              view.SIGMAS_CHANNEL: set(view.sigmas(cov))}
    paths = [p['value'] for i, c in LAYOUT['configById'].items() if i.startswith('Plot!')
             for p in c['paths']]
    assert paths
    for path in paths:
        topic, _, field = path.partition('.')
        assert field in fields.get(topic, set()), path
    plotted = {p.partition('.')[0] for p in paths}
    assert plotted == {view.ERRORS_CHANNEL, view.SIGMAS_CHANNEL}
    assert {'/relloc/errors.position_m', '/relloc/errors.heading_rad'} <= set(paths)


def test_setup_installs_it_with_the_config_files():
    captured = {}
    with mock.patch('setuptools.setup', lambda **kwargs: captured.update(kwargs)), \
            contextlib.chdir(ROOT):
        runpy.run_path(str(ROOT / 'setup.py'))
    files = dict(captured['data_files'])[os.path.join('share', 'relloc_ros', 'config')]
    assert 'config/foxglove_layout.json' in files
