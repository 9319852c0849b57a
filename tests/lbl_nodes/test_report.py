"""lbl report: one self-contained HTML page with the day's figures and table."""

import base64
import re
from pathlib import Path

import pytest

from lbl_nodes.bagfiles.simulated import SimulatedDay, day_messages
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES, lbl_typestore
from lbl_nodes.bagfiles.write import TopicSpec, write_bag
from lbl_nodes.cli import main as lbl_main
from lbl_nodes.report.html import REPORT_FILE, Report, build_report, main, render_html
from lbl_nodes.topics import TOPICS
from tests.lbl_nodes.day_bag import day_bag_fixture

#: Each module fixture simulates and renders a day (tens of seconds).
pytestmark = pytest.mark.slow

PNG = b"\x89PNG\r\n\x1a\n"


day_bag = day_bag_fixture(SimulatedDay(duration_s=1200.0, seed=5), "report")


@pytest.fixture(scope="module")
def report(day_bag: Path) -> Report:
    return build_report(day_bag)


def test_report_page_holds_every_figure_inline(report: Report) -> None:
    page = render_html(report)
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) == 7  # Figs. 2, 10, 11b, 12a-c, 12d, 12e, 8b
    assert all(base64.b64decode(image).startswith(PNG) for image in images)
    assert not re.search(r'(src|href)="(?!data:)', page)  # nothing to fetch: self-contained
    for caption in ("Fig. 2", "Fig. 10", "Fig. 11b", "Fig. 12a-c", "Fig. 12d", "Fig. 12e", "8b"):
        assert caption in page
    for row in ("Pings", "Valid responses", "Rejected by the nodes: no_response", "RMSE EKF"):
        assert row in page


def test_report_table_figures(report: Report) -> None:
    table = dict(report.table)
    assert table["Pings"].startswith("300 (node 1: 100")
    assert table["Duration"] == "0 h 20 min"
    assert table["Estimator configuration"] == "defaults (none recorded in the bag)"
    smoother = float(table["RMSE EKF + RTS smoother, where ranges exist"].removesuffix(" m"))
    assert smoother < float(table["RMSE EKF, all epochs"].removesuffix(" m")) < 5.0
    assert "RMSE EKF + RTS smoother, glider deeper than 20 m" in table
    assert "pings answered" in report.headline and "where ranges exist" in report.headline
    assert "below 20 m" not in render_html(report)


@pytest.fixture(scope="module")
def ranges_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Ten minutes of /lbl/ranges only (no attitude, so no estimate)."""
    path = tmp_path_factory.mktemp("report") / "ranges"
    messages = day_messages(SimulatedDay(duration_s=600.0))
    ranges = [m for m in messages if m[0] == TOPICS["ranges"]]
    write_bag(path, {TOPICS["ranges"]: TopicSpec(TOPIC_TYPES[TOPICS["ranges"]])}, ranges)
    return path


def test_a_day_without_attitude_still_shows_the_pings(ranges_bag: Path) -> None:
    report = build_report(ranges_bag)
    assert len(report.figures) == 2
    assert "No estimate: the bag has no glider attitude" in report.headline


def test_cli_report_refuses_to_overwrite(
    tmp_path: Path, ranges_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "out")
    assert lbl_main(["report", str(ranges_bag), "--out", out]) == 0
    assert [p.name for p in (tmp_path / "out").iterdir()] == [REPORT_FILE]
    assert main([str(ranges_bag), "--out", out]) == 2
    assert "exists" in capsys.readouterr().err
    assert main([str(ranges_bag), "--out", out, "--force"]) == 0
    assert main([str(tmp_path / "none"), "--out", str(tmp_path / "o2")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_two_laptops_bags_give_the_one_days_page(tmp_path: Path, report: Report) -> None:
    messages = day_messages(SimulatedDay(duration_s=1200.0, seed=5))
    ranges_type = TOPIC_TYPES[TOPICS["ranges"]]

    def on_laptop_1(topic: str, data: bytes) -> bool:  # node 1's ranges, attitude and truth
        return (
            topic != TOPICS["ranges"]
            or lbl_typestore().deserialize_cdr(data, ranges_type).node_id == 1
        )

    first = [m for m in messages if on_laptop_1(m[0], m[2])]
    second = [m for m in messages if not on_laptop_1(m[0], m[2])]
    for name, own in (("laptop1", first), ("laptop2", second)):
        write_bag(tmp_path / name, {t: TopicSpec(TOPIC_TYPES[t]) for t, _, _ in own}, own)
    together = build_report([tmp_path / "laptop1", tmp_path / "laptop2"])
    assert together.title.endswith("(laptop1, laptop2)")
    assert together.table == report.table and together.headline == report.headline


def test_the_page_says_which_estimator_configuration_it_used(tmp_path: Path, day_bag: Path) -> None:
    (tmp_path / "c.yaml").write_text("tat_s: 0.021\n")
    given = build_report(day_bag, tmp_path / "c.yaml")
    assert dict(given.table)["Estimator configuration"] == str(tmp_path / "c.yaml")


def test_the_page_names_the_batch_smoother(tmp_path: Path, day_bag: Path, report: Report) -> None:
    """``smoother.method: batch``: the table says how the batch solve went and scores the batch
    track under its name; the default page names the EKF + RTS and has no such row."""
    (tmp_path / "batch.yaml").write_text("smoother:\n  method: batch\n")
    batch = build_report(day_bag, tmp_path / "batch.yaml")
    table = dict(batch.table)
    assert table["Smoother"].startswith("batch MAP, ") and ", converged; 0 of " in table["Smoother"]
    observed = float(table["RMSE batch smoother, where ranges exist"].removesuffix(" m"))
    default = dict(report.table)
    rts = float(default["RMSE EKF + RTS smoother, where ranges exist"].removesuffix(" m"))
    assert observed != rts and observed < 1.1 * rts
    assert not [name for name in table if "RTS" in name]
    assert "Smoother" not in default
