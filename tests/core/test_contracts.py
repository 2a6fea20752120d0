"""Every implementation of a contract has every method of it, so callers call them directly."""

from __future__ import annotations

import pytest

from m2hri_edge.backends.base import ChatBackend, ContrastCache, PrefillChat, PrefixCache, StreamingChat
from m2hri_edge.backends.fakes import ReplayChat, WarmingPrefillChat
from m2hri_edge.backends.llama_cpp import LlamaCppChat
from m2hri_edge.backends.openai_http import OpenAIHTTPChat
from m2hri_edge.bridge.executor import BridgeExecutor
from m2hri_edge.config import CoordinatorConfig
from m2hri_edge.console.session_wrappers import HaltableExecutor, OperatorOverride
from m2hri_edge.coordination.base import Decider
from m2hri_edge.coordination.coordinator import Coordinator, LocalDecider
from m2hri_edge.execution.base import Executor, RecordingExecutor, RobotCamera
from m2hri_edge.execution.twin import TwinExecutor
from m2hri_edge.types import Action


def _members(protocol: type) -> set[str]:
    return {n for n in vars(protocol) if not n.startswith("_")}


def test_the_contracts_name_what_the_session_calls():
    assert {"execute", "execute_approved", "stop"} <= _members(Executor)
    assert {"decide", "close", "tau"} <= _members(Decider)


@pytest.mark.parametrize("cls", [RecordingExecutor, TwinExecutor, BridgeExecutor, HaltableExecutor])
def test_every_executor_has_every_method_of_the_contract(cls):
    missing = {n for n in _members(Executor) if not callable(getattr(cls, n, None))}
    assert not missing, f"{cls.__name__} lacks {sorted(missing)}"


@pytest.mark.parametrize("cls", [Coordinator, LocalDecider, OperatorOverride])
def test_every_decider_has_every_member_of_the_contract(cls):
    missing = {n for n in _members(Decider) if n not in dir(cls)}
    assert not missing, f"{cls.__name__} lacks {sorted(missing)}"


def test_a_halted_executor_refuses_approved_actions_and_passes_them_on_after_resume():
    inner = RecordingExecutor()
    halting = HaltableExecutor(inner)
    speak = Action("speak", {"text": "hi"})
    halting.halted.set()
    assert not halting.execute_approved("Nova", speak, {"id": "a"}).ok
    assert inner.log == []
    halting.halted.clear()
    assert halting.execute_approved("Nova", speak, {"id": "a"}).ok
    assert inner.log == [("Nova", speak)]


def test_the_local_decider_and_its_operator_override_satisfy_the_contract():
    local = LocalDecider(ReplayChat(), CoordinatorConfig())
    override = OperatorOverride(local)
    assert isinstance(local, Decider) and isinstance(override, Decider)
    assert override.tau == local.tau == 0.5
    override.close()


@pytest.mark.parametrize(
    ("cls", "contracts"),
    [
        (LlamaCppChat, (ChatBackend, StreamingChat, PrefillChat, PrefixCache, ContrastCache)),
        (OpenAIHTTPChat, (ChatBackend, StreamingChat)),
        (WarmingPrefillChat, (ChatBackend, StreamingChat, PrefillChat, PrefixCache, ContrastCache)),
    ],
)
def test_each_chat_backend_has_every_method_of_the_contracts_it_offers(cls, contracts):
    for contract in contracts:
        missing = {n for n in _members(contract) if not callable(getattr(cls, n, None))}
        assert not missing, f"{cls.__name__} lacks {sorted(missing)} of {contract.__name__}"


def test_only_an_executor_with_a_robot_camera_offers_one_even_behind_the_operators_halt():
    assert issubclass(BridgeExecutor, RobotCamera)
    assert not isinstance(RecordingExecutor(), RobotCamera)
    assert not isinstance(HaltableExecutor(RecordingExecutor()), RobotCamera)
