"""Every node class of the launcher's table declares its parameters one way (iq_common.params.ParamSpec):
each with a description, each number with a range, and all take one constructor signature."""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path
from typing import Any

import pytest
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter

from _ros import Spinner
from iq_common.params import ParamSpec
from iq_common.runtime import check_ranges
from iq_relay.kinds import RELAY_KINDS
from iq_relay.launch import NODE_CLASSES

pytestmark = pytest.mark.ros

NUMBERS = (ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE)
# Declared by rclpy itself (its time source; its type description service), not by the lab's nodes.
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}
# Numbers without a range, where none makes sense: none today (every count, time and rate has an envelope).
NO_RANGE: set[tuple[str, str]] = set()


def _classes() -> list[tuple[str, type, str]]:
    """(module, class, default node name) of every node class in the launcher's table; the relay: per kind."""
    out = []
    for entry in NODE_CLASSES.values():
        found = getattr(importlib.import_module(entry.module), entry.node_class)
        if isinstance(found, dict):
            out += [(entry.module, cls, RELAY_KINDS[kind].default_node_name) for kind, cls in found.items()]
        else:
            out.append((entry.module, found, entry.default_name))
    return out


CLASSES = _classes()
IDS = [cls.__name__ for _, cls, _ in CLASSES]


def test_the_launchers_table_names_every_node_module() -> None:
    assert set(NODE_CLASSES) == {"grid_sim.node", "iq_relay.nodes.replay", "iq_relay.nodes.relay",
                                 "iq_relay.nodes.logger", "iq_relay.nodes.recorder", "grid_sim.sv_publisher",
                                 "iq_relay.nodes.sv_subscriber", "iq_relay.nodes.goose_publisher",
                                 "iq_relay.nodes.pcap_recorder"}
    assert {cls.__name__ for _, cls, _ in CLASSES} == {"GridSimNode", "ReplayNode", "TD21RelayNode", "QuadRelayNode",
                                                        "ComparisonLogger", "McapRecorder", "SvPublisherNode",
                                                        "SvSubscriberNode", "GoosePublisherNode", "PcapRecorderNode"}


@pytest.mark.parametrize("module, cls, default_name", CLASSES, ids=IDS)
def test_every_node_class_takes_one_constructor_signature(module: str, cls: type, default_name: str) -> None:
    params = list(inspect.signature(cls.__init__).parameters.values())
    assert [p.name for p in params] == ["self", "node_name", "kwargs"]
    assert params[1].default == default_name and params[1].kind == inspect.Parameter.POSITIONAL_OR_KEYWORD
    assert params[2].kind == inspect.Parameter.VAR_KEYWORD


def _declared(cls: type, spinner: Spinner, tmp_path: Path) -> dict[str, ParameterDescriptor]:
    """Every parameter an instance of cls declares, with its descriptor as rclpy holds it."""
    declared: dict[str, ParameterDescriptor] = {}

    class Probe(cls):  # type: ignore[misc, valid-type]
        def declare_parameters(self, namespace: str, parameters: list[Any], ignore_override: bool = False) -> Any:
            result = super().declare_parameters(namespace, parameters, ignore_override)
            for entry in parameters:
                declared[entry[0]] = self.describe_parameter(entry[0])
            return result

    overrides = [Parameter("out_dir", value=str(tmp_path / "out")), Parameter("output_dir", value=str(tmp_path / "bag")),
                 Parameter("path", value=str(tmp_path / "absent.mcap"))]
    node = None
    try:
        node = Probe(node_name=f"probe_{cls.__name__.lower()}", context=spinner.context, parameter_overrides=overrides)
    except FileNotFoundError:
        assert cls.__name__ == "ReplayNode"  # nothing to replay there: raised after its declarations
    finally:
        if node is not None:
            node.destroy_node()
    return declared


def _table(module: str, cls: type) -> tuple[ParamSpec, ...]:
    if module == "iq_relay.nodes.relay":
        from iq_relay.nodes.relay import _COMMON_SPECS
        return (*_COMMON_SPECS, *cls.specs)  # type: ignore[attr-defined]
    table: tuple[ParamSpec, ...] = importlib.import_module(module)._PARAMETERS
    assert all(isinstance(spec, ParamSpec) for spec in table)
    return table


@pytest.fixture(scope="module")
def spinner() -> Spinner:
    with Spinner("parameter_tests") as s:
        yield s


@pytest.mark.parametrize("module, cls, default_name", CLASSES, ids=IDS)
def test_every_parameter_is_declared_from_its_table_with_a_description_and_numbers_with_a_range(
        spinner: Spinner, tmp_path: Path, module: str, cls: type, default_name: str) -> None:
    declared = _declared(cls, spinner, tmp_path)
    own = {name: d for name, d in declared.items() if name not in RCLPY_OWN}
    assert list(own) == [spec.name for spec in _table(module, cls)]
    for name, d in own.items():
        assert d.description.strip(), f"{cls.__name__}.{name}: no description"
        if d.type in NUMBERS and (cls.__name__, name) not in NO_RANGE:
            assert list(d.floating_point_range) or list(d.integer_range), f"{cls.__name__}.{name}: a number without range"
            assert not (d.type == ParameterType.PARAMETER_INTEGER and d.floating_point_range), name
            assert not (d.type == ParameterType.PARAMETER_DOUBLE and d.integer_range), name


def test_the_recorder_keeps_its_settings_read_only(spinner: Spinner, tmp_path: Path) -> None:
    from iq_relay.nodes.recorder import McapRecorder

    declared = _declared(McapRecorder, spinner, tmp_path)
    assert all(d.read_only for name, d in declared.items() if name not in RCLPY_OWN)


def test_a_spec_refuses_a_default_outside_its_range_and_a_range_on_a_non_number() -> None:
    with pytest.raises(ValueError, match="outside its range"):
        ParamSpec("x", 2.0, "x", (0.0, 1.0))
    with pytest.raises(ValueError, match="only a number has a range"):
        ParamSpec("flag", True, "a flag", (0, 1))
    with pytest.raises(ValueError, match="only a number has a range"):
        ParamSpec("name", "", "a name", (0, 1))


def test_check_ranges_reads_a_spec_table() -> None:
    table = (ParamSpec("rate", 1.0, "× real time", (0.001, 1000.0)), ParamSpec("path", "", "what to replay"))
    check_ranges(table, {"rate": ("--rate", 2.0), "path": ("--path", "x")})
    with pytest.raises(ValueError, match=r"--rate must be in \[0.001, 1000\]"):
        check_ranges(table, {"rate": ("--rate", 0.0)})
