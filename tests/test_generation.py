"""Reward-machine generation (issue 6) against a real OpenAI-compatible server on loopback.

The server is pytest-httpserver's (werkzeug on 127.0.0.1); the client is the real ``openai`` one.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import time

import pytest
import torch
from pytest_httpserver import HTTPServer
from tensordict import TensorDict
from werkzeug import Request, Response

from torchrl_nrt.cli import main
from torchrl_nrt.envs import load_rm, make_env
from torchrl_nrt.generation import (
    STEPS,
    ChatClient,
    CodeInAnswerError,
    EndpointStatusError,
    EndpointTimeoutError,
    EndpointUnreachableError,
    Entry,
    GeneratedFilesError,
    GenerationError,
    GenerationFailedError,
    Task,
    entries_from_spec,
    generate,
    initial_messages,
    load_generated,
    make_env_generated,
    save_generated,
)
from torchrl_nrt.generation.parse import parse_labeler, parse_machine, parse_propositions
from torchrl_nrt.transforms import LabelingTransform
from torchrl_nrt.translation import is_rm_isomorphic, match

from .conftest import DATA
from .nrt_cli import nrt_process

GEN = DATA / "generation"
ENDPOINT = "/v1/chat/completions"
ENTRIES = (
    Entry("x_position", description="the robot's x coordinate (m)"),
    Entry("reward_ctrl", description="the control penalty of the last step"),
    Entry("observation", (17,), description="joint positions and velocities"),
)
TASK = Task("HalfCheetah", (GEN / "halfcheetah.txt").read_text(encoding="utf-8"), ENTRIES)


def answer(name: str) -> str:
    return (GEN / name).read_text(encoding="utf-8")


GOOD = [answer(f"halfcheetah_good/{step}.md") for step in STEPS]


def completion(text: str) -> dict:
    return {
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "created": 0,
        "model": "test-model",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
    }


def serve(httpserver: HTTPServer, *replies: str | int) -> None:
    """Queues replies in order: a string is an assistant message, an int an HTTP error status."""
    for reply in replies:
        handler = httpserver.expect_ordered_request(ENDPOINT, method="POST")
        if isinstance(reply, int):
            handler.respond_with_json({"error": {"message": f"status {reply}"}}, status=reply)
        else:
            handler.respond_with_json(completion(reply))


def sent_messages(httpserver: HTTPServer) -> list[list[dict]]:
    return [req.get_json()["messages"] for req, _ in httpserver.log]


@pytest.fixture(autouse=True)
def _no_proxy(monkeypatch):
    for var in ("HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy", "all_proxy"):
        monkeypatch.delenv(var, raising=False)


@pytest.fixture
def client(httpserver: HTTPServer) -> ChatClient:
    return ChatClient(httpserver.url_for("/v1"), "test-model", timeout=10, backoff=0.01)


def labels_on_grid(rm, conditions, xs: torch.Tensor) -> torch.Tensor:
    td = TensorDict({"x_position": xs}, batch_size=xs.shape)
    return LabelingTransform(rm, conditions).label(None, td)


@pytest.fixture(scope="module")
def shipped_cheetah():
    # the paper's A.3 positions, as in the task text
    env = make_env("SparseHalfCheetah", checkpoints=(2.0, 4.0, 6.0, 8.0))
    yield env
    env.close()


# ---------------------------------------------------------------- the recorded HalfCheetah answer


def test_recorded_halfcheetah_answer_matches_the_shipped_machine_and_labels(httpserver, client, shipped_cheetah):
    serve(httpserver, *GOOD)
    result = generate(client, TASK)
    httpserver.check_assertions()

    shipped = load_rm("SparseHalfCheetah")
    assert is_rm_isomorphic(shipped, result.rm)  # the paper's Fig. 2 vs Fig. 7 claim
    found = match(shipped, result.rm)
    assert found.kind == "isomorphic"
    assert found.proposition_map == {"cp2": "c", "cp4": "e", "cp6": "f", "cp8": "g", "goal": "a"}

    # the same labels on the same x positions (boundaries included), through the proposition map
    labeler = shipped_cheetah.transform[-2]
    assert isinstance(labeler, LabelingTransform)
    xs = torch.cat([torch.linspace(-5.0, 15.0, 401, dtype=torch.float64), torch.tensor([2.0, 4.0, 6.0, 8.0, 10.0])])
    expected = labeler.label(None, TensorDict({"x_position": xs}, batch_size=xs.shape))
    got = labels_on_grid(result.rm, result.conditions, xs)
    columns = [labeler.propositions.index(found.proposition_map[p]) for p in result.rm.propositions]
    assert torch.equal(got, expected[:, columns])
    assert got.any(0).all() and not got.all(0).any()  # every label both fires and does not, on the grid


def test_each_answer_is_appended_before_the_next_question(httpserver, client):
    serve(httpserver, *GOOD)
    result = generate(client, TASK)
    first, second, third = sent_messages(httpserver)
    assert first == initial_messages(TASK)
    assert [m["role"] for m in first[:2]] == ["system", "user"]
    assert "A reward machine is defined as follows" in first[0]["content"]  # A.2.3
    few_shot = "".join(m["content"] for m in first)
    assert '{"key": "x_position", "op": ">", "value": 2}' in few_shot  # the example's event function, as JSON
    assert "self.info['x_position']" in first[-1]["content"]  # the user's description, verbatim
    assert '"observation": vector of 17 numbers' in first[-1]["content"]
    assert second[: len(first)] == first
    assert second[len(first)] == {"role": "assistant", "content": GOOD[0]}
    assert "Design the get event function" in second[-1]["content"]
    assert third[len(second)] == {"role": "assistant", "content": GOOD[1]}
    assert "Design the reward machine" in third[-1]["content"]
    assert result.messages[-1] == {"role": "assistant", "content": GOOD[2]}
    assert result.problems == ()


def test_api_key_comes_from_the_named_environment_variable(httpserver, monkeypatch):
    monkeypatch.setenv("NRT_TEST_KEY", "sk-loopback")
    serve(httpserver, "hello")
    chat = ChatClient(httpserver.url_for("/v1"), "test-model", api_key_env="NRT_TEST_KEY", timeout=10)
    assert chat.complete([{"role": "user", "content": "hi"}]) == "hello"
    request = httpserver.log[0][0]
    assert request.headers["Authorization"] == "Bearer sk-loopback"
    assert request.get_json()["model"] == "test-model"


# ---------------------------------------------------------------- retries on bad answers


def test_malformed_machine_is_fed_back_and_corrected_on_the_second_attempt(httpserver, client):
    serve(httpserver, GOOD[0], GOOD[1], answer("malformed_machine.md"), GOOD[2])
    result = generate(client, TASK, max_attempts=3)
    requests = sent_messages(httpserver)
    assert len(requests) == 4
    assert [p.step for p in result.problems] == ["machine"]
    problem = result.problems[0].problem
    assert "machine:4: expected an edge" in problem and "'!cp2' RewardControl()" in problem
    retry = requests[3]
    assert retry[-2] == {"role": "assistant", "content": answer("malformed_machine.md")}
    assert retry[-1]["role"] == "user" and problem in retry[-1]["content"]
    assert "Design the reward machine" in retry[-1]["content"]
    assert is_rm_isomorphic(load_rm("SparseHalfCheetah"), result.rm)


def test_always_malformed_machine_raises_a_typed_error_listing_every_attempt(httpserver, client):
    bad = ["malformed_machine.md", "overlapping_machine.md", "unknown_proposition_machine.md"]
    serve(httpserver, GOOD[0], GOOD[1], *(answer(b) for b in bad))
    with pytest.raises(GenerationFailedError) as info:
        generate(client, TASK, max_attempts=3)
    err = info.value
    assert isinstance(err, GenerationError) and isinstance(err, ValueError)
    assert err.step == "machine"
    assert [(p.step, p.attempt) for p in err.problems] == [("machine", 1), ("machine", 2), ("machine", 3)]
    message = str(err)
    assert "after 3 attempt(s)" in message
    assert "machine, attempt 1: the reward machine is malformed: machine:4: expected an edge" in message
    assert "machine, attempt 2: the reward machine is malformed: machine:4: edges leaving state 0 overlap" in message
    assert "machine, attempt 3: the machine's formulas use proposition(s) ['fallen']" in message
    assert len(httpserver.log) == 5  # no fourth machine request
    assert err.transcript[-1]["content"] == answer(bad[-1])


# ---------------------------------------------------------------- the endpoint


def test_http_500_then_success_retries_with_backoff(httpserver):
    waits: list[float] = []
    chat = ChatClient(httpserver.url_for("/v1"), "test-model", timeout=10, backoff=0.25, sleep=waits.append)
    serve(httpserver, 500, 503, "recovered")
    assert chat.complete([{"role": "user", "content": "hi"}]) == "recovered"
    assert waits == [0.25, 0.5]  # exponential backoff
    assert len(httpserver.log) == 3


def test_429_honours_retry_after(httpserver):
    waits: list[float] = []
    chat = ChatClient(httpserver.url_for("/v1"), "test-model", timeout=10, backoff=5.0, sleep=waits.append)
    httpserver.expect_ordered_request(ENDPOINT, method="POST").respond_with_json(
        {"error": {"message": "slow down"}}, status=429, headers={"Retry-After": "0.125"}
    )
    serve(httpserver, "ok")
    assert chat.complete([{"role": "user", "content": "hi"}]) == "ok"
    assert waits == [0.125]


def test_500_every_time_gives_up_after_the_retries(httpserver):
    chat = ChatClient(httpserver.url_for("/v1"), "test-model", timeout=10, max_retries=2, sleep=lambda s: None)
    serve(httpserver, 500, 500, 500)
    with pytest.raises(EndpointStatusError, match=r"answered HTTP 500 after 3 attempt\(s\)") as info:
        chat.complete([{"role": "user", "content": "hi"}])
    assert info.value.status == 500
    assert len(httpserver.log) == 3


def test_400_is_not_retried(httpserver):
    chat = ChatClient(httpserver.url_for("/v1"), "test-model", timeout=10, sleep=lambda s: pytest.fail("retried"))
    serve(httpserver, 401)
    with pytest.raises(EndpointStatusError, match="HTTP 401.*'OPENAI_API_KEY'"):
        chat.complete([{"role": "user", "content": "hi"}])
    assert len(httpserver.log) == 1


def test_timeout_gives_a_clear_error():
    def slow(request: Request) -> Response:
        time.sleep(1.5)
        return Response(json.dumps(completion("too late")), content_type="application/json")

    server = HTTPServer(host="127.0.0.1", port=0, threaded=True)
    server.expect_request(ENDPOINT, method="POST").respond_with_handler(slow)
    server.start()
    try:
        chat = ChatClient(server.url_for("/v1"), "test-model", timeout=0.3)
        start = time.monotonic()
        with pytest.raises(EndpointTimeoutError, match=r"did not answer within 0\.3 s \(model 'test-model'\)"):
            chat.complete([{"role": "user", "content": "hi"}])
        assert time.monotonic() - start < 1.2  # not retried
    finally:
        server.clear()
        server.stop()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_endpoint_gives_a_clear_error():
    url = f"http://127.0.0.1:{free_port()}/v1"
    chat = ChatClient(url, "test-model", timeout=5)
    with pytest.raises(EndpointUnreachableError, match=rf"cannot reach the endpoint '{url}'"):
        chat.complete([{"role": "user", "content": "hi"}])


# ---------------------------------------------------------------- untrusted answers


@pytest.mark.parametrize("name", ["python_event_function.md", "untagged_code_event_function.md"])
def test_python_event_function_is_rejected_and_never_run(httpserver, client, tmp_path, name):
    sentinel = tmp_path / "pwned.txt"
    code = answer(name).replace("SENTINEL_PATH", str(sentinel))
    serve(httpserver, GOOD[0], code, code)
    with pytest.raises(GenerationFailedError) as info:
        generate(client, TASK, max_attempts=2)
    assert info.value.step == "labeler"
    assert all(isinstance(p.problem, str) and "program code" in p.problem for p in info.value.problems)
    assert "the event function must be the JSON labeler spec" in str(info.value)
    assert not sentinel.exists()
    assert list(tmp_path.iterdir()) == []


def test_python_event_function_then_json_succeeds_without_running_anything(httpserver, client, tmp_path):
    sentinel = tmp_path / "pwned.txt"
    code = answer("python_event_function.md").replace("SENTINEL_PATH", str(sentinel))
    serve(httpserver, GOOD[0], code, GOOD[1], GOOD[2])
    result = generate(client, TASK)
    assert [p.step for p in result.problems] == ["labeler"]
    assert "a ```python block" in sent_messages(httpserver)[2][-1]["content"]
    assert sorted(result.labeler) == ["cp2", "cp4", "cp6", "cp8", "goal"]
    assert not sentinel.exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('```json\n{"cp2": {"key": "x_pos", "op": ">", "value": 2}}\n```', "unknown entry 'x_pos'"),
        ('```json\n{"cp2": {"key": "observation", "op": ">", "value": 2}}\n```', 'give an "index" from 0 to 16'),
        (
            '```json\n{"cp2": {"key": "observation", "index": 17, "op": ">", "value": 2}}\n```',
            "index 17 is out of range",
        ),
        ('```json\n{"cp2": {"key": "x_position", "index": 0, "op": ">", "value": 2}}\n```', "is a scalar"),
        ('```json\n{"cp2": {"key": "x_position", "op": "=>", "value": 2}}\n```', "unknown comparison '=>'"),
        ('```json\n{"cp2": {"key": "x_position", "op": ">", "value": "2"}}\n```', "must be a finite number"),
        ("```json\n{}\n```", "no condition for proposition(s) ['cp2']"),
        (
            '```json\n{"cp2": {"key": "x_position", "op": ">", "value": 2}, "z": {"not": {}}}\n```',
            "['z'], which are not",
        ),
        ('```json\n{"cp2": {"key": "x_position", "op": ">", "value": 2},}\n```', "is not valid JSON"),
    ],
)
def test_labeler_checks(text, message):
    with pytest.raises(GenerationError, match=None) as info:
        parse_labeler(text, ["cp2"], ENTRIES)
    assert message in str(info.value)


def test_labeler_keys_from_the_env_spec(shipped_cheetah):
    entries = entries_from_spec(shipped_cheetah.observation_spec, batch_dims=len(shipped_cheetah.batch_size))
    assert {e.key: e.shape for e in entries} == {"observation": (17,), "x_position": (), "reward_ctrl": ()}
    assert parse_labeler(GOOD[1], ["cp2", "cp4", "cp6", "cp8", "goal"], entries)["cp2"]["value"] == 2.0
    # plain keys, as the spec lists them, are accepted too (their shapes are then not checked)
    task = Task("HalfCheetah", TASK.description, list(shipped_cheetah.observation_spec.keys(True, True)))
    assert parse_labeler(GOOD[1], ["cp2", "cp4", "cp6", "cp8", "goal"], task.entries)["goal"]
    with pytest.raises(GenerationError, match="unknown entry 'x_pos'"):
        parse_labeler('```json\n{"a": {"key": "x_pos", "op": ">", "value": 2}}\n```', ["a"], task.entries)


def test_proposition_and_machine_checks():
    assert parse_propositions('Answer: ```json\n["c", "!c", "e"]\n```') == {"c": "", "e": ""}
    for bad, message in [('```json\n["!c"]\n```', "'!c' is not allowed"), ("```json\n{}\n```", "no proposition")]:
        with pytest.raises(GenerationError, match=message):
            parse_propositions(bad)
    lost = "```rm\n0\n[2]\n(0, 2, 'a', ConstantRewardFunction(1))\n(1, 2, 'a', RewardControl())\n```"
    with pytest.raises(GenerationError, match=r"state\(s\) \[1\] cannot be reached"):
        parse_machine(lost, ["a"])
    with pytest.raises(CodeInAnswerError):
        parse_machine("```\nimport os\nos.remove('x')\n```", ["a"])


# ---------------------------------------------------------------- files and loading


def test_saved_files_replace_the_shipped_machine(httpserver, client, tmp_path):
    serve(httpserver, *GOOD)
    files = save_generated(generate(client, TASK), tmp_path / "out", model="test-model")
    rm, conditions = load_generated(files.folder)
    assert is_rm_isomorphic(load_rm("SparseHalfCheetah"), rm)
    assert json.loads(files.labeler.read_text())["cp4"] == {"not": {"key": "x_position", "op": "<=", "value": 4.0}}
    transcript = json.loads(files.transcript.read_text())
    assert transcript["outcome"] == "ok" and transcript["model"] == "test-model"
    assert len(transcript["messages"]) == len(initial_messages(TASK)) + 5
    env = make_env_generated("SparseHalfCheetah", files.folder, seed=0)
    try:
        data = env.rollout(3)
        assert data["next", "rm_labels"].shape == (3, 5)
        assert env.transform[-1].rm == rm
    finally:
        env.close()


def test_load_generated_rejects_a_labeler_that_does_not_fit(tmp_path):
    (tmp_path / "machine.rm").write_text("0\n[1]\n(0, 1, 'a', ConstantRewardFunction(1))\n")
    (tmp_path / "labeler.json").write_text(json.dumps({"b": {"key": "x", "op": ">", "value": 1}}))
    with pytest.raises(GeneratedFilesError, match=r"defines \['b'\] but the machine's propositions are \['a'\]"):
        load_generated(tmp_path)
    (tmp_path / "labeler.json").write_text("{not json")
    with pytest.raises(GeneratedFilesError, match="is not valid JSON"):
        load_generated(tmp_path)


# ---------------------------------------------------------------- the CLI


def nrt(*args: str) -> subprocess.CompletedProcess:  # its own process, without the proxy variables
    return nrt_process(*args, env={k: v for k, v in os.environ.items() if "proxy" not in k.lower()})


KEYS = ["--key", "x_position=the robot's x coordinate (m)", "--key", "reward_ctrl", "--key", "observation:17"]


def test_cli_dry_run_prints_the_prompts_without_network(httpserver):
    result = nrt("generate", "--env-description", str(GEN / "halfcheetah.txt"), *KEYS, "--name", "HalfCheetah",
                 "--base-url", httpserver.url_for("/v1"), "--model", "m", "--dry-run")  # fmt: skip
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert out.startswith("=== system ===\n")
    assert "self.info['x_position']" in out
    assert '"x_position": scalar; the robot\'s x coordinate (m)' in out
    for q in ("Design the set of propositional symbols", "Design the get event function", "Design the reward machine"):
        assert out.count(q) == 2  # the worked example's and the task's
    assert httpserver.log == []


def test_cli_generate_writes_the_files_and_prints_the_transcript_path(httpserver, tmp_path, capsys):
    serve(httpserver, GOOD[0], GOOD[1], answer("malformed_machine.md"), GOOD[2])
    out = tmp_path / "gen"
    result = nrt("generate", "--env-description", str(GEN / "halfcheetah.txt"), *KEYS,
                 "--base-url", httpserver.url_for("/v1"), "--model", "test-model", "-o", str(out),
                 "--max-attempts", "2")  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines() == [
        f"wrote {out / 'machine.rm'}",
        f"wrote {out / 'labeler.json'}",
        f"transcript: {out / 'transcript.json'}",
    ]
    assert "retried: machine, attempt 1:" in result.stderr
    assert sorted(p.name for p in out.iterdir()) == ["labeler.json", "machine.rm", "transcript.json"]
    assert main(["check", str(out / "machine.rm"), "--strict", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["propositions"] == ["cp2", "cp4", "cp6", "cp8", "goal"]
    assert "halfcheetah" in sent_messages(httpserver)[0][-1]["content"]  # --name defaults to the file name


def run_main(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_generate_failure_exits_1_and_keeps_the_transcript(httpserver, tmp_path, capsys):
    serve(httpserver, GOOD[0], GOOD[1], answer("malformed_machine.md"), answer("overlapping_machine.md"))
    out = tmp_path / "gen"
    code, _, err = run_main(capsys, "generate", "--env-description", str(GEN / "halfcheetah.txt"), *KEYS,
                            "--base-url", httpserver.url_for("/v1"), "--model", "m", "-o", str(out),
                            "--max-attempts", "2")  # fmt: skip
    assert code == 1
    assert "error: no usable answer to the 'machine' question after 2 attempt(s)" in err
    assert "machine, attempt 2:" in err
    assert f"transcript: {out / 'transcript.json'}" in err
    assert not (out / "machine.rm").exists()
    transcript = json.loads((out / "transcript.json").read_text())
    assert transcript["outcome"] == "failed" and len(transcript["problems"]) == 2


def test_cli_dry_run_reads_the_entries_from_an_env(capsys):
    description = str(GEN / "halfcheetah.txt")
    args = ["--env", "SparseHalfCheetah", "--key", "x_position=the x coordinate", "--dry-run"]
    code, out, err = run_main(capsys, "generate", "--env-description", description, *args)
    assert code == 0, err
    task_part = out.split("Now the task.")[1]
    assert '"x_position": scalar; the x coordinate' in task_part
    assert '"observation": vector of 17 numbers' in task_part and '"reward_ctrl": scalar' in task_part
    assert "rm_" not in task_part


def test_cli_generate_unreachable_and_missing_options(tmp_path, capsys):
    url = f"http://127.0.0.1:{free_port()}/v1"
    base = ["generate", "--env-description", str(GEN / "halfcheetah.txt"), *KEYS]
    code, _, err = run_main(capsys, *base, "--base-url", url, "--model", "m", "-o", str(tmp_path / "o"))
    assert code == 1 and "cannot reach the endpoint" in err
    assert json.loads((tmp_path / "o" / "transcript.json").read_text())["outcome"] == "failed"
    code, _, err = run_main(capsys, *base, "--model", "m")
    assert code == 1 and "nrt generate needs --base-url, -o (or --dry-run)" in err
    code, _, err = run_main(capsys, "generate", "--env-description", str(GEN / "halfcheetah.txt"), "--dry-run")
    assert code == 1 and "give --key NAME" in err
