"""Order CSV files: write/read round trip, WMS column aliases and mappings, clear read errors."""

from __future__ import annotations

import pytest

from app.domain.params import BASELINE, PRESETS
from app.domain.warehouse import Warehouse
from sim_client.arrivals import OrderGenerator
from sim_client.orders_io import COLUMNS, OrdersFileError, parse_column_map, read_orders, write_orders

SC = BASELINE.replace(horizon_minutes=120.0)
WH = Warehouse.from_scenario(SC)


def _write(tmp_path, text: str, name: str = "o.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_round_trip(tmp_path) -> None:
    """Writing generated days to CSV and reading them back gives equal orders, day by day and epoch by epoch."""
    sc = PRESETS["human-only-40"].replace(horizon_minutes=120.0)
    wh = Warehouse.from_scenario(sc)
    gen = OrderGenerator(sc, 5)
    days = [(d, gen.day(d)) for d in (0, 1, 4)]
    p = tmp_path / "orders.csv"
    rows = write_orders(p, days, sc.epoch_minutes)
    assert rows == sum(len(e) for _, day in days for e in day)
    assert p.read_text().splitlines()[0] == ",".join(COLUMNS)
    back = read_orders(p, wh)
    assert sorted(back) == [0, 1, 4]
    for d, day in days:
        assert back[d] == day
    assert any(o.human_only for _, day in days for e in day for o in e)


def test_round_trip_keeps_fractional_minutes(tmp_path) -> None:
    """Non-integral minutes and explicit deadlines survive the round trip."""
    from app.domain.model import Order

    day = [[Order("x", 11, 0.25, 7.5, True)], [Order("y", 12, 5.0, 20.125)]] + [[] for _ in range(SC.epochs - 2)]
    p = tmp_path / "o.csv"
    write_orders(p, [(0, day)], SC.epoch_minutes)
    assert read_orders(p, WH)[0] == day


def test_wms_column_aliases(tmp_path) -> None:
    """A WMS export with day, order_id, epoch_index, arrival_minute, pickup_node, human_only reads as expected."""
    p = _write(
        tmp_path,
        "day,order_id,epoch_index,arrival_minute,pickup_node,human_only\n"
        "0,A1,0,1.5,11,true\n"
        "0,A2,3,15,12,0\n"
        "2,A1,1,5,13,no\n",
    )
    days = read_orders(p, WH)
    assert sorted(days) == [0, 2]
    a1 = days[0][0][0]
    assert (a1.id, a1.node, a1.arrival, a1.deadline, a1.human_only) == ("A1", 11, 1.5, 16.5, True)
    a2 = days[0][3][0]
    assert (a2.arrival, a2.deadline, a2.human_only) == (15.0, 30.0, False)
    assert days[2][1][0].node == 13


def test_epoch_only_and_minute_only_files(tmp_path) -> None:
    """Without a minute column the minute is epoch x epoch length; without an epoch column it comes from the minute."""
    only_epoch = read_orders(_write(tmp_path, "day,id,slot,node\n0,a,2,11\n", "e.csv"), WH)
    o = only_epoch[0][2][0]
    assert (o.arrival, o.deadline) == (10.0, 25.0)
    only_minute = read_orders(_write(tmp_path, "day,id,time,location\n0,a,12.5,11\n", "m.csv"), WH)
    assert only_minute[0][2][0].arrival == 12.5


def test_explicit_column_mapping(tmp_path) -> None:
    """parse_column_map turns 'field=column' pairs into a mapping that read_orders honours."""
    mapping = parse_column_map("epoch=period_no, pickup_node = bin ,order_id=ref")
    assert mapping == {"epoch": "period_no", "pickup_node": "bin", "order_id": "ref"}
    assert parse_column_map(None) == {} and parse_column_map("") == {}
    p = _write(tmp_path, "day,ref,period_no,bin\n0,r1,4,33\n")
    days = read_orders(p, WH, mapping)
    assert days[0][4][0].id == "r1" and days[0][4][0].node == 33
    with pytest.raises(OrdersFileError, match="mapped column 'nope'"):
        read_orders(p, WH, {"epoch": "nope"})


@pytest.mark.parametrize(
    ("spec", "needle"),
    [("epoch", "expected FIELD=COLUMN"), ("speed=x", "unknown field 'speed'")],
)
def test_bad_column_maps(spec: str, needle: str) -> None:
    """A malformed column mapping raises OrdersFileError naming the problem."""
    with pytest.raises(OrdersFileError, match=needle):
        parse_column_map(spec)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "it is empty"),
        ("day,epoch,order_id,pickup_node\n", "no orders"),
        ("day,epoch,order_id\n0,0,a\n", r"missing column\(s\) pickup_node"),
        ("day,order_id,pickup_node\n0,a,11\n", "epoch or minute"),
        ("epoch,order_id,pickup_node\n0,a,11\n", r"missing column\(s\) day"),
        ("day,epoch,order_id,pickup_node\n0,0,a,100\n", r"line 2, column pickup_node.*unknown node"),
        ("day,epoch,order_id,pickup_node\n0,0,a,-1\n", "unknown node"),
        ("day,epoch,order_id,pickup_node\n0,0,a,x\n", "column pickup_node"),
        ("day,minute,order_id,pickup_node\n0,-5,a,11\n", r"column minute.*negative"),
        ("day,minute,order_id,pickup_node\n0,nan,a,11\n", "column minute"),
        ("day,epoch,order_id,pickup_node\n0,-1,a,11\n", "column epoch"),
        ("day,epoch,order_id,pickup_node\n0,24,a,11\n", r"outside the day's 24 epochs"),
        ("day,epoch,order_id,pickup_node\n-1,0,a,11\n", "column day"),
        ("day,epoch,order_id,pickup_node\n0,0,a,11\n0,1,a,12\n", r"line 3: order id 'a' repeats on day 0"),
        ("day,epoch,order_id,pickup_node\n0,0,,11\n", "column order_id"),
        ("day,epoch,order_id,pickup_node,human_only\n0,0,a,11,maybe\n", "column human_only"),
        ("day,minute,order_id,pickup_node,deadline\n0,10,a,11,5\n", "column deadline"),
        ("day,epoch,order_id,pickup_node\n0,0,a\n", "line 2: 3 fields"),
    ],
)
def test_read_errors(tmp_path, text: str, needle: str) -> None:
    """Each malformed orders file raises OrdersFileError naming the file, line or column at fault."""
    p = _write(tmp_path, text)
    with pytest.raises(OrdersFileError, match=needle) as info:
        read_orders(p, WH)
    assert str(p) in str(info.value)


def test_same_id_on_different_days_is_fine(tmp_path) -> None:
    """Order ids only need to be unique within a day."""
    days = read_orders(_write(tmp_path, "day,epoch,order_id,pickup_node\n0,0,a,11\n1,0,a,11\n"), WH)
    assert days[0][0][0].id == days[1][0][0].id == "a"


def test_missing_file(tmp_path) -> None:
    """A missing orders file raises OrdersFileError."""
    with pytest.raises(OrdersFileError, match="cannot be read"):
        read_orders(tmp_path / "none.csv", WH)


def test_minute_outside_its_epoch_is_rejected(tmp_path) -> None:
    """A row whose arrival minute does not fall in its epoch is rejected (it would be offered before it arrives)."""
    p = _write(tmp_path, "day,epoch,minute,order_id,pickup_node\n0,0,100,a,11\n")
    with pytest.raises(OrdersFileError, match="minute"):
        read_orders(p, WH)
