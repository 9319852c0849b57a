"""The fixture of the tests that read, replay or report a simulated day written as a bag."""

from collections.abc import Callable
from pathlib import Path
from typing import Literal

import pytest

from lbl_nodes.bagfiles.simulated import SimulatedDay, write_simulated_day


def day_bag_fixture(
    day: SimulatedDay, folder: str, scope: Literal["module", "session"] = "module"
) -> Callable[[pytest.TempPathFactory], Path]:
    """A fixture (of ``scope``) giving ``day`` written once as the rosbag2 MCAP folder
    ``day`` in a new temporary folder named after ``folder``."""

    @pytest.fixture(scope=scope, name="day_bag")
    def day_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
        """The simulated day of this module, written once as a rosbag2 MCAP folder."""
        path = tmp_path_factory.mktemp(folder) / "day"
        write_simulated_day(path, day)
        return path

    return day_bag
