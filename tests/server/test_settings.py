"""Settings: loopback detection, the token rule, the environment."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from server.main import main, serve
from server.settings import Settings, is_loopback


@pytest.mark.parametrize("host", ["127.0.0.1", "127.1.2.3", "::1", "[::1]", "localhost", "LOCALHOST"])
def test_loopback(host):
    assert is_loopback(host)


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.5", "example.com", ""])
def test_not_loopback(host):
    assert not is_loopback(host)


def test_exposure_needs_a_token():
    assert Settings().check_exposure() is None
    assert "token" in Settings(host="0.0.0.0").check_exposure()
    assert Settings(host="0.0.0.0", token="s3cret").check_exposure() is None


def test_from_env_and_flags():
    s = Settings.from_env({"WORKCELL_TOKEN": "abc", "WORKCELL_DATA_DIR": "/tmp/wc"}, port=9000, seed=None)
    assert s.token == "abc" and s.data_dir == Path("/tmp/wc") and s.port == 9000 and s.seed == 0
    assert Settings.from_env({"WORKCELL_TOKEN": "abc"}, token="flag").token == "flag"
    assert Settings.from_env({}).token is None
    assert Settings(token="  ").token is None


@pytest.mark.parametrize("bad", [0, -1, float("nan"), float("inf"), "fast"])
def test_time_scale_is_positive_or_instant(bad):
    with pytest.raises(ValidationError):
        Settings(time_scale=bad)
    assert Settings(time_scale="instant").instant
    assert not Settings(time_scale=2.5).instant


def test_serve_refuses_an_exposed_host_without_token(capsys):
    assert serve(Settings(host="0.0.0.0", viewer=False)) == 2
    err = capsys.readouterr().err
    assert "not a loopback address" in err and "WORKCELL_TOKEN" in err


def test_main_refuses_too(capsys, monkeypatch):
    monkeypatch.delenv("WORKCELL_TOKEN", raising=False)
    assert main(["--host", "0.0.0.0", "--no-viewer"]) == 2
    assert "refusing" in capsys.readouterr().err


def test_bad_time_scale_flag(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--time-scale", "-3"])
    assert exc.value.code == 2


def test_workcell_serve_is_a_subcommand(capsys, monkeypatch):
    from twin.cli import build_parser
    from workcell import cli
    monkeypatch.delenv("WORKCELL_TOKEN", raising=False)
    assert cli.main(["serve", "--host", "0.0.0.0", "--no-viewer"]) == 2
    assert "refusing" in capsys.readouterr().err
    args = build_parser(cli.COMMANDS).parse_args(["serve", "--port", "0", "--time-scale", "instant", "--seed", "3"])
    from server.main import settings_from_args
    s = settings_from_args(args)
    assert s.port == 0 and s.instant and s.seed == 3 and s.viewer


def test_serve_refuses_an_unknown_scenario(capsys):
    assert serve(Settings(scenario="no-such-scenario", viewer=False)) == 2
    err = capsys.readouterr().err
    assert "unknown scenario 'no-such-scenario'" in err and "paper-1993" in err


@pytest.mark.parametrize(("args", "says"), [
    (["--port", "99999"], "--port: Input should be less than or equal to 65535 (given: 99999)"),
    (["--seed", "-1"], "--seed: Input should be greater than or equal to 0 (given: -1)")])
def test_a_setting_out_of_range_is_one_line(capsys, monkeypatch, args, says):
    monkeypatch.delenv("WORKCELL_TOKEN", raising=False)
    assert main([*args, "--no-viewer"]) == 2
    assert capsys.readouterr().err == f"workcell serve: error: {says}\n"


def test_serve_refuses_a_data_folder_it_cannot_record_into(capsys, tmp_path):
    """The server records every session: a --data-dir that is a file is refused
    at start, not logged beside a server that then records nothing."""
    (tmp_path / "a-file").write_text("x")
    assert serve(Settings(data_dir=tmp_path / "a-file", viewer=False)) == 2
    err = capsys.readouterr().err
    assert err.startswith("workcell serve: error: cannot make the data folder's recordings/")
    assert err.count("\n") == 1
