"""Airport files from OurAirports' runways.csv: thresholds, displaced
thresholds, traffic sides and elevations as the data gives them; closed
rows and helipads left out; rows that cannot be a runway refused by name;
the shipped files are what the importer makes of the data."""
import math
import re
from pathlib import Path

import pytest

from companion.airspace.airport import load_airport
from companion.airspace.ourairports import AirportImportError, airport_toml, import_airport
from companion.cli import main as companion_main
from companion.config import ConfigError, params_path
from companion.geo import LocalFrame

DATA = Path(__file__).parent / "data" / "ourairports"
RUNWAYS = DATA / "runways.csv"


def imported(tmp_path, *args) -> tuple[int, Path]:
    out = tmp_path / "airport.toml"
    return companion_main(["airport", "import", *args, "--runways", str(RUNWAYS), "--out", str(out)]), out


def test_a_single_runway_with_right_traffic_on_one_end(tmp_path):
    code, out = imported(tmp_path, "KPAO", "--right", "31", "--airports", str(DATA / "airports.csv"))
    assert code == 0
    ap = load_airport(out)
    assert ap.name == "Palo Alto Airport"
    assert {r.ident: r.pattern_side for r in ap.runways} == {"13": +1, "31": -1}
    assert ap.field_elevation == pytest.approx(7 * 0.3048)                # airports.csv's elevation
    assert (ap.frame.lat0_deg, ap.frame.lon0_deg) == pytest.approx((37.461101532, -122.114997864))  # its point
    r13 = ap.runway("13")
    assert math.degrees(r13.heading) == pytest.approx(137.9, abs=0.1)     # from the thresholds
    assert r13.width == pytest.approx(70 * 0.3048)
    assert r13.length == pytest.approx(792, abs=2)                        # 2,441 ft between the ends


def test_a_displaced_threshold_moves_the_landing_threshold_down_the_runway():
    """K12N 03/21: 1,981 ft, 21's threshold displaced 699 ft: 1,282 ft between the landing thresholds."""
    a = import_airport("K12N", RUNWAYS)
    r21 = next(e for e in a.ends if e.ident == "21")
    r03 = next(e for e in a.ends if e.ident == "03")
    assert r21.displaced_ft == 699 and r03.displaced_ft == 0
    f = LocalFrame(41.0061, -74.7393, 0.0)
    end21 = f.to_local(41.011199951171875, -74.73670196533203, 0.0)     # the physical runway end
    thr21 = f.to_local(r21.lat, r21.lon, 0.0)
    thr03 = f.to_local(r03.lat, r03.lon, 0.0)
    assert math.dist(end21[:2], thr21[:2]) == pytest.approx(699 * 0.3048, abs=0.5)
    assert math.dist(thr03[:2], thr21[:2]) == pytest.approx(1282 * 0.3048, rel=0.03)
    assert (r03.lat, r03.lon) == pytest.approx((41.006099700927734, -74.73930358886719))


def test_closed_rows_and_helipads_are_left_out_and_said_so():
    a = import_airport("KDED", RUNWAYS)
    assert [e.ident for e in a.ends] == ["05", "23", "12", "30"]
    assert any("08/26" in s and "closed" in s for s in a.skipped)
    assert any("18/36" in s and "closed" in s for s in a.skipped)
    with pytest.raises(AirportImportError, match="00A has no runway to land on.*H1/ \\(row 269408\\): a helipad"):
        import_airport("00A", RUNWAYS)


def test_the_field_elevation_is_the_highest_runway_end_without_airports_csv():
    assert import_airport("K38D", RUNWAYS).elevation_ft == 1162


@pytest.mark.parametrize("args, message", [
    (["K00V"], r"row 241705 \(K00V N/S\): no threshold coordinates for N .*--skip N/S"),
    (["XZERO"], r"row 900001 \(XZERO 09/27\): a runway of zero length"),
    (["XDISP"], r"row 900002 \(XDISP 18/36\): le_displaced_threshold_ft 4000 does not fit"),
    (["KXXX"], r"no runways for airport 'KXXX'"),
    (["KPAO", "--right", "13R"], r"--right 13R: KPAO has no such runway end \(it has 13 31\)"),
    (["KPAO", "--skip", "1/19"], r"--skip 1/19: KPAO has no such runway \(it has 13/31\)"),
    (["KPAO", "--calm-wind", "04"], r"--calm-wind 04: KPAO has no such runway end"),
    (["KPAO", "--airports", "/nonexistent/airports.csv"], r"airports.csv: file not found"),
])
def test_bad_rows_and_bad_options_are_named_and_nothing_is_written(tmp_path, capsys, args, message):
    code, out = imported(tmp_path, *args)
    assert code != 0
    assert re.search(message, capsys.readouterr().err)
    assert not out.exists()


def test_a_refused_row_can_be_left_out_on_purpose(tmp_path):
    code, out = imported(tmp_path, "K00V", "--skip", "N/S")
    assert code == 0
    text = out.read_text()
    assert "# left out: N/S (row 241705): --skip" in text
    assert sorted(r.ident for r in load_airport(out).runways) == ["08", "15", "26", "33"]


def test_an_existing_file_is_not_replaced_without_force(tmp_path, capsys):
    out = tmp_path / "airport.toml"
    out.write_text("# my hand-made file\n")
    args = ["airport", "import", "KPAO", "--runways", str(RUNWAYS), "--out", str(out)]
    assert companion_main(args) != 0
    assert "exists: give --force" in capsys.readouterr().err
    assert out.read_text() == "# my hand-made file\n"
    assert companion_main([*args, "--force"]) == 0 and "KPAO" in out.read_text()


def test_a_hand_edited_threshold_that_disagrees_with_the_heading_is_refused(tmp_path):
    text = airport_toml(import_airport("KPAO", RUNWAYS))
    bad = tmp_path / "kpao.toml"
    bad.write_text(text.replace("heading_deg_true = 137.9", "heading_deg_true = 150"))
    with pytest.raises(ConfigError, match=r"heading_deg_true': is 150 but the thresholds lie 137.9 deg apart"):
        load_airport(bad)


SHIPPED = [("kpao", ["KPAO", "--right", "31", "--name", "Palo Alto"]),
           ("kded", ["KDED", "--name", "DeLand Municipal"]),
           ("k38d", ["K38D", "--name", "Salem Airpark"]),
           ("k12n", ["K12N", "--name", "Aeroflex-Andover"]),
           ("k00v", ["K00V", "--name", "Meadow Lake", "--skip", "N/S"])]


@pytest.mark.parametrize("name, args", SHIPPED)
def test_the_shipped_airport_files_are_the_importers_output(tmp_path, name, args):
    code, out = imported(tmp_path, *args)
    assert code == 0
    assert out.read_text() == params_path("airports", f"{name}.toml").read_text()


def test_the_shipped_airports_have_the_shapes_the_readme_names():
    ap = {n: load_airport(params_path("airports", f"{n}.toml")) for n, _ in SHIPPED}
    assert [r.pattern_side for r in ap["kpao"].runways] == [+1, -1]         # right traffic on 31
    assert ap["k00v"].field_elevation >= 5000 * 0.3048                      # high: 6,874 ft
    assert max(r.length for r in ap["k12n"].runways) < 1000 * 0.3048 * 2    # a short strip
    h = {r.ident: math.degrees(r.heading) for r in ap["k38d"].runways}
    assert abs(h["10L"] - h["10R"]) < 2                                     # parallel
    h = {r.ident: math.degrees(r.heading) for r in ap["kded"].runways}
    assert 45 < abs(h["05"] - h["12"]) < 135                                # crossing
