"""deploy/'s files made runnable here: the shipped text with only the machine-specific
parts replaced (certificate paths, ports, the public name), so what is checked and what
a participant walks through is the routing a lab installs."""

from __future__ import annotations

import re
import shutil
import ssl
import subprocess
import time
from pathlib import Path

import httpx

import requires

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
CADDYFILE = DEPLOY / "Caddyfile"
NGINX_SITE = DEPLOY / "nginx" / "hai.conf"
UNITS = (DEPLOY / "hai.service", DEPLOY / "hai@.service")


def tool(name: str, package: str) -> str:
    path = shutil.which(name) or shutil.which(name, path="/usr/sbin:/usr/bin:/sbin:/bin")
    if path is None:
        requires.missing(name, f"`make debian` (or `make test`) installs it as root (apt-get install {package})")
    return path


def self_signed(folder: Path) -> tuple[Path, Path]:
    """A certificate for 127.0.0.1 that the tests trust (nginx -t reads the files)."""
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(
        [tool("openssl", "openssl"), "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(cert),
         "-days", "2", "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    return cert, key


def nginx_site(upstreams: list[int], *, cert: Path, key: Path, https_port: int = 443, http_port: int = 80) -> str:
    """deploy/nginx/hai.conf with these certificate files, upstream ports and listening ports."""
    text = NGINX_SITE.read_text(encoding="utf-8")
    text = text.replace("/etc/letsencrypt/live/lab.example.org/fullchain.pem", str(cert))
    text = text.replace("/etc/letsencrypt/live/lab.example.org/privkey.pem", str(key))
    servers = "".join(f"    server 127.0.0.1:{p} max_fails=1 fail_timeout=5s;\n" for p in upstreams)
    text, n = re.subn(r"    server 127\.0\.0\.1:8000 [^\n]*\n", servers, text)
    assert n == 1, "deploy/nginx/hai.conf no longer has its one upstream line"
    if https_port != 443:
        text = text.replace("listen 443 ssl http2;", f"listen 127.0.0.1:{https_port} ssl http2;").replace(
            "    listen [::]:443 ssl http2;\n", ""
        )
        text = text.replace("listen 80;", f"listen 127.0.0.1:{http_port};").replace("    listen [::]:80;\n", "")
    return text


def nginx_main(folder: Path, site: str) -> Path:
    """A main nginx.conf of the test's own (pid, logs, temp files in `folder`) including `site`."""
    (folder / "sites").mkdir(parents=True, exist_ok=True)
    (folder / "tmp").mkdir(exist_ok=True)
    (folder / "sites" / "hai.conf").write_text(site, encoding="utf-8")
    main = folder / "nginx.conf"
    main.write_text(
        f"pid {folder}/nginx.pid;\nerror_log {folder}/error.log;\nevents {{}}\n"
        f"http {{\n  access_log off;\n  client_body_temp_path {folder}/tmp;\n  proxy_temp_path {folder}/tmp;\n"
        f"  include {folder}/sites/*.conf;\n}}\n",
        encoding="utf-8",
    )
    return main


def caddyfile(upstreams: list[int], *, https_port: int | None = None, http_port: int | None = None) -> str:
    """deploy/Caddyfile with these upstream ports; with ports, served on loopback with Caddy's
    own test certificate authority (`tls internal`) instead of Let's Encrypt."""
    text = CADDYFILE.read_text(encoding="utf-8")
    text, n = re.subn(r"\tto 127\.0\.0\.1:8000\n", "\tto " + " ".join(f"127.0.0.1:{p}" for p in upstreams) + "\n", text)
    assert n == 1, "deploy/Caddyfile no longer has its one `to` line"
    if https_port is not None:
        text = text.replace(
            "\temail it@lab.example.org\n",
            f"\tadmin off\n\tskip_install_trust\n\tdefault_bind 127.0.0.1\n"
            f"\tauto_https disable_redirects\n\thttp_port {http_port}\n\thttps_port {https_port}\n",
        )
        text = text.replace("lab.example.org {", "127.0.0.1 {\n\ttls internal")
    return text


class Proxy:
    """A running nginx or Caddy on loopback, stopped by `stop`."""

    def __init__(self, proc: subprocess.Popen[bytes], url: str, log: Path):
        self.proc, self.url, self.log = proc, url, log

    def wait_up(self, cafile: str, timeout: float = 120.0) -> Proxy:
        verify = ssl.create_default_context(cafile=cafile)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the proxy exited with {self.proc.returncode}:\n{self.log.read_text(errors='replace')[-3000:]}")
            try:
                if httpx.get(self.url + "/healthz", verify=verify, timeout=2.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        self.stop()
        raise RuntimeError(f"the proxy did not come up in {timeout} s:\n{self.log.read_text(errors='replace')[-3000:]}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
