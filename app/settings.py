"""Server settings: one pydantic-settings model, overridable by env (HAI_...) and a config file.

Precedence, highest first: values passed in code (the CLI's options), environment
variables (``HAI_PORT=8001``, nested with ``__``: ``HAI_FIELD__WALK_SPEED=1.0``), the
config file named by ``HAI_CONFIG`` (``.json`` or ``.toml``), the defaults below.
"""

from __future__ import annotations

import ipaddress
import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, SecretStr, field_validator, model_validator
from pydantic_settings import (
    BaseSettings,
    JsonConfigSettingsSource,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

from app.schemas import PAPER_CONDITIONS, QuestionnaireConfig
from model.params import DT, Behaviour, EstimatorConfig, FieldConfig
from model.protocol import TRIAL_OBJECTS, TRIAL_TASKS
from model.robots import ModelRobotConfig, RandomWalkerConfig

PACKAGE_DIR = Path(__file__).resolve().parent
DEFAULT_QUESTIONNAIRE = PACKAGE_DIR / "questionnaire_default.json"
#: The page assets: app/static/ in an installed package (setup.py copies static/ there),
#: the checkout's static/ beside app/ in an editable install.
STATIC_DIR = PACKAGE_DIR / "static" if (PACKAGE_DIR / "static").is_dir() else PACKAGE_DIR.parent / "static"
DB_FILE = "hai.sqlite3"
ADMIN_TOKEN_FILE = "admin_token"
#: The participant's first-person view (docs/PROTOCOL.md): eye height in metres, horizontal field of view.
EYE_HEIGHT = 1.6
HORIZONTAL_FOV_DEG = 90.0


class RobotSettings(BaseModel):
    """Everything about the robots except what a condition sets (psi, initial state)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    behaviour: Behaviour = Behaviour()
    observed: Behaviour = Field(default_factory=lambda: ModelRobotConfig(psi=0.0).observed)
    estimator: EstimatorConfig = EstimatorConfig()
    reset_each_task: bool = True
    g_rate_hz: float = Field(20.0, gt=0, le=1000.0, description="how often g applies psi per second (docs/MODEL.md)")
    random_walker: RandomWalkerConfig = RandomWalkerConfig()


class Settings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="HAI_",
        env_nested_delimiter="__",
        extra="forbid",
        frozen=True,
        validate_default=True,
    )

    data: Path = Field(Path("data"), description="the data folder: database, generated admin token")
    database_url: str | None = Field(
        None, description="default: sqlite:///<data>/hai.sqlite3; or postgresql+psycopg://user@host:port/db for several servers"
    )
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    base_url: str | None = Field(None, description="what participant links start with; default http://host:port")
    admin_token: SecretStr | None = Field(None, description="HAI_ADMIN_TOKEN; unset: generated once into the data folder")
    admin_token_file: Path | None = Field(
        None,
        description="HAI_ADMIN_TOKEN_FILE: a file holding the token (systemd's LoadCredential=, deploy/hai.service), read when HAI_ADMIN_TOKEN is unset",
    )

    field: FieldConfig = FieldConfig()
    robot: RobotSettings = RobotSettings()
    familiarization_walks: int = Field(4, ge=1, le=50)
    practice_walks: int = Field(4, ge=1, le=50)
    questionnaire_file: Path = DEFAULT_QUESTIONNAIRE

    event_loop: Literal["asyncio", "uvloop"] = Field(
        "uvloop",
        description="uvicorn's event loop: uvloop's sockets take about a quarter less CPU per participant (hai bench load --views)",
    )
    commit_interval: float = Field(0.25, gt=0.0, le=0.5, description="s between sample commits (crash loss window)")
    storage_max_rows: int = Field(200_000, ge=1000, description="sample rows held in memory while the storage fails (~0.7 KB each: 140 MB)")
    storage_pause_after: float = Field(
        45.0, gt=0, le=600, description="s a passing lock may delay writes before the trials pause (a full disk pauses at once)"
    )
    sqlite_busy_timeout_s: float = Field(
        10.0,
        gt=0,
        le=600,
        description="SQLite: how long a statement waits for another process's write lock before it fails (the writer then retries)",
    )
    gc_pace_s: float = Field(
        0.05, ge=0, le=1.0, description="s between the loop's young collections (app/live/gcpace.py); 0: CPython's trigger"
    )
    trail_seconds: float = Field(60.0, gt=0, le=600)
    second_tab: Literal["takeover", "refuse"] = "takeover"
    ws_max_message_bytes: int = Field(2048, ge=256, le=65536, description="key websocket: larger messages are dropped")
    # The page sends its face yaw up to once a display frame, what it drew once a tick, and
    # its key and stick changes: about 100 a second at 60 frames/s.
    ws_rate_per_s: float = Field(240.0, gt=0, description="key websocket: sustained messages per second")
    ws_burst: int = Field(480, ge=1)
    ws_close_after_s: float = Field(1.0, gt=0, le=60, description="a websocket over its budget this long is closed")
    connect_rate_per_s: float = Field(1.0, gt=0, description="websocket connections per participant token and second, sustained")
    connect_burst: int = Field(10, ge=1, description="... and at once (a reload opens two)")
    login_per_minute: float = Field(10.0, gt=0, description="wrong experimenter tokens per client address a minute (burst 5)")
    # Connections and websocket frames, below the application (app/web/netguard.py, app/web/wsguard.py).
    max_connections: int = Field(4000, ge=16, description="connections at once (lowered to fit the descriptor limit); more get 503")
    connections_per_address: int = Field(
        128, ge=1, description="connections at once from one address (IPv6: one /64); the trusted proxies are exempt"
    )
    trusted_proxies: list[str] = Field(
        ["127.0.0.1", "::1"], description="addresses whose X-Forwarded-For names the client (its last hop not in this list)"
    )
    header_timeout_s: float = Field(10.0, gt=0, le=300, description="a request's headers must arrive within this of its connection")
    body_timeout_s: float = Field(30.0, gt=0, le=600, description="... and its body within this of its headers")
    ws_frames_per_s: float = Field(400.0, gt=0, description="websocket frames of any kind (pings, fragments) per connection and second")
    ws_frame_burst: int = Field(800, ge=16)
    ws_bytes_per_s: float = Field(512 * 1024, gt=0, description="websocket bytes per connection and second, sustained")
    ws_frame_close_after_s: float = Field(0.5, gt=0, le=10, description="a websocket over its frame or byte budget this long is closed")
    ws_byte_burst: int = Field(2 * 1024 * 1024, ge=1 << 20, description="... at once (at least one largest message, 1 MiB)")
    heavy_workers: int = Field(1, ge=1, le=8, description="web exports and replay recordings built at once, each in its own worker process")
    heavy_queue: int = Field(4, ge=0, le=100, description="... waiting for a worker; more get 503")
    max_clock_skew_s: float = Field(
        5.0, gt=0, le=3600, description="PostgreSQL: refuse to start when this machine's clock is further than this from the database's"
    )
    arrivals_per_minute: float = Field(20.0, gt=0, description="study link: new participants a minute per client address (burst 10)")
    study_arrivals_per_minute: float = Field(600.0, gt=0, description="... and per study over all addresses (burst 60)")
    preview_cap: int = Field(
        20, ge=0, le=10_000, description="study link: preview participants (no platform ID) under way at once per study"
    )
    strict_loop: bool = Field(False, description="tests: a database call on the event loop raises instead of being logged")

    @model_validator(mode="before")
    @classmethod
    def _token_from_file(cls, data: Any) -> Any:
        # A token file keeps the secret off the command line and out of the unit's environment.
        if not isinstance(data, dict) or not data.get("admin_token_file") or data.get("admin_token"):
            return data
        path = Path(data["admin_token_file"])
        try:
            value = path.read_text(encoding="utf-8").strip()
        except OSError as e:
            raise ValueError(f"admin_token_file {path}: cannot read it ({e.strerror})") from None
        if not value:
            raise ValueError(f"admin_token_file {path} is empty: write the experimenter token into it")
        return {**data, "admin_token": value}

    @field_validator("base_url")
    @classmethod
    def _http_url(cls, v: str | None) -> str | None:
        if v is not None and not (v.startswith("http://") or v.startswith("https://")):
            raise ValueError("base_url must start with http:// or https://")
        return v.rstrip("/") if v else v

    lease_seconds: float = Field(
        10.0, ge=2.0, le=300.0, description="a participant's lease on this server; a crashed server's expires after this"
    )
    # The page draws the participant's own motion; the server logs it from the page's input.
    input_rewind: float = Field(
        0.5, ge=0.0, le=2.0, description="s: how far back a late key or stick change is put where it happened (one-way delay it covers)"
    )
    idle_evict_seconds: float = Field(
        600.0,
        ge=1.0,
        le=86_400.0,
        description="s a loaded participant with no page open and nothing running stays in memory (then reloaded from the store on return)",
    )
    drawn_wait: float = Field(
        0.6,
        ge=0.0,
        le=2.0,
        description="s a tick's row waits for the page's report of what it drew (0: rows go without it); "
        "the page sends its reports every 0.1 s, a loaded browser draws a frame every 0.1 s",
    )
    drawn_max_error: float = Field(
        2.0, gt=0.0, le=20.0, description="m: a drawn pose farther than this from the logged one is impossible (the page is closed after 5)"
    )

    @field_validator("database_url")
    @classmethod
    def _known_database(cls, v: str | None) -> str | None:
        if v is None or not v.strip():
            return None
        v = v.strip()
        if v.startswith("postgresql://") or v.startswith("postgres://"):
            v = "postgresql+psycopg://" + v.split("://", 1)[1]  # psycopg 3 is the driver we install
        if v.startswith("sqlite:///") and len(v) > len("sqlite:///"):
            return v
        if v.startswith("postgresql+psycopg://"):
            return v
        raise ValueError("use sqlite:///PATH or postgresql+psycopg://USER[:PASSWORD]@HOST[:PORT]/DATABASE")

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        path = os.environ.get("HAI_CONFIG")
        if path:
            p = Path(path)
            if not p.is_file():
                raise ValueError(f"HAI_CONFIG={path}: no such file")
            if p.suffix.lower() == ".toml":
                sources.append(TomlConfigSettingsSource(settings_cls, toml_file=p))
            elif p.suffix.lower() == ".json":
                sources.append(JsonConfigSettingsSource(settings_cls, json_file=p))
            else:
                raise ValueError(f"HAI_CONFIG={path}: use a .json or .toml file")
        return tuple(sources)

    # --- derived ---------------------------------------------------------------------

    @property
    def db_url(self) -> str:
        return self.database_url or f"sqlite:///{(self.data / DB_FILE).as_posix()}"

    @property
    def is_sqlite(self) -> bool:
        return self.db_url.startswith("sqlite:///")

    @property
    def db_path(self) -> Path:
        """The SQLite file (only meaningful when `is_sqlite`)."""
        if not self.is_sqlite:
            raise ValueError("the database is not a SQLite file")
        return Path(self.db_url.removeprefix("sqlite:///"))

    @property
    def db_label(self) -> str:
        """Where the data are, for messages: the file, or the server without the password."""
        if self.is_sqlite:
            return str(self.db_path)
        from sqlalchemy.engine import make_url

        return make_url(self.db_url).render_as_string(hide_password=True)

    @property
    def public_base_url(self) -> str:
        if self.base_url:
            return self.base_url
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}"

    def questionnaire(self) -> QuestionnaireConfig:
        try:
            raw = json.loads(self.questionnaire_file.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"questionnaire file {self.questionnaire_file}: {e}") from None
        return QuestionnaireConfig.model_validate(raw)

    def experiment_config(self) -> dict[str, Any]:
        """The whole configuration that shapes the data (meta.json): no ports, paths or secrets."""
        f = self.field
        return {
            "dt": DT,
            "field": {
                **f.model_dump(mode="json", exclude={"poles"}),
                "poles": {str(k): list(v) for k, v in sorted(f.poles.items())},
                "eye_height": EYE_HEIGHT,
                "horizontal_fov_deg": HORIZONTAL_FOV_DEG,
            },
            "robot": self.robot.model_dump(mode="json"),
            "familiarization_walks": self.familiarization_walks,
            "practice_walks": self.practice_walks,
            "trial_tasks": TRIAL_TASKS,
            "trial_objects": TRIAL_OBJECTS,
            "questionnaire": self.questionnaire().model_dump(mode="json"),
            "rotation": [c.spec() for c in PAPER_CONDITIONS],
        }


@dataclass(frozen=True)
class AdminToken:
    value: str
    source: Literal["env", "file", "generated"]


def resolve_admin_token(settings: Settings) -> AdminToken:
    """HAI_ADMIN_TOKEN if set; else the token kept in the data folder, generated once (0600)."""
    if settings.admin_token is not None and settings.admin_token.get_secret_value():
        return AdminToken(settings.admin_token.get_secret_value(), "env")
    path = settings.data / ADMIN_TOKEN_FILE
    settings.data.mkdir(parents=True, exist_ok=True)
    try:
        # O_EXCL: two processes starting at once agree on one token.
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        value = path.read_text(encoding="ascii").strip()
        if len(value) < 22:
            raise ValueError(f"{path} holds no usable token; delete it to have one generated") from None
        return AdminToken(value, "file")
    value = secrets.token_urlsafe(32)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(value + "\n")
    return AdminToken(value, "generated")


#: Off loopback the experimenter's token must be one they chose, at least this long.
MIN_EXPOSED_TOKEN_LENGTH = 16


class UnsafeBindError(RuntimeError):
    """The settings would expose the server without a token the experimenter set."""


def is_loopback_host(host: str) -> bool:
    h = host.strip().strip("[]").lower()
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def check_bind(settings: Settings) -> None:
    """Refuse to listen beyond loopback unless the experimenter set a real token.

    A token generated into the data folder is fine on 127.0.0.1 (only this machine can
    reach the server), but on a network the experimenter must have chosen it and know it.
    Here, not in app/web: `hai serve` checks it before the server's imports (a second).
    """
    if is_loopback_host(settings.host):
        return
    token = settings.admin_token.get_secret_value() if settings.admin_token is not None else ""
    where = settings.host or "all interfaces"
    if not token:
        raise UnsafeBindError(
            f"refusing to listen on {where}: other machines could reach the experimenter pages, "
            "but no admin token was set. Set HAI_ADMIN_TOKEN (e.g. `export HAI_ADMIN_TOKEN=$(python -c "
            "'import secrets; print(secrets.token_urlsafe(32))')`), or bind to 127.0.0.1 and put an "
            "HTTPS reverse proxy in front (docs/RELIABILITY.md, Access)."
        )
    if len(token) < MIN_EXPOSED_TOKEN_LENGTH:
        raise UnsafeBindError(
            f"refusing to listen on {where}: HAI_ADMIN_TOKEN has {len(token)} characters, "
            f"at least {MIN_EXPOSED_TOKEN_LENGTH} are needed on a network (use a random one)."
        )
