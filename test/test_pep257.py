# Copyright 2015 Open Source Robotics Foundation, Inc.
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

from pathlib import Path

from ament_pep257.main import main
import pytest

ROOT = Path(__file__).resolve().parents[1]
# The template's argv=['.', 'test'], made independent of the current directory.
PATHS = [str(p) for p in (ROOT / 'relloc_ros', ROOT / 'test', ROOT / 'launch', ROOT / 'setup.py')
         if p.exists()]
# STYLE.md asks for Google-style docstrings ("Args:", "Returns:"), which ament's convention
# rejects: it wants numpy section underlines (D406, D407), a blank line after the last section
# (D413) and the summary on the second line (D213). Swap those for Google's rule, summary on the
# first line (D212); everything else is ament's convention.
GOOGLE_STYLE = ['--add-ignore', 'D213', 'D406', 'D407', 'D413', '--add-select', 'D212']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=PATHS + GOOGLE_STYLE)
    assert rc == 0, 'Found code style errors / warnings'
