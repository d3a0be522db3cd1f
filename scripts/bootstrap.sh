# Sourced by scripts/demo and scripts/test: make .venv with the project installed.
# Idempotent: the venv is created once; pip runs again only when pyproject.toml changes.
set -euo pipefail
EHFDI_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
EHFDI_VENV="${EHFDI_VENV:-$EHFDI_ROOT/.venv}"
_py="${PYTHON:-python3}"

_make_venv() {
  "$_py" -m venv "$EHFDI_VENV" >/dev/null 2>&1 && "$EHFDI_VENV/bin/python" -m pip --version >/dev/null 2>&1
}

if [ ! -x "$EHFDI_VENV/bin/python" ] || ! "$EHFDI_VENV/bin/python" -m pip --version >/dev/null 2>&1; then
  echo "bootstrap: creating $EHFDI_VENV" >&2
  rm -rf "$EHFDI_VENV"
  if ! _make_venv; then
    rm -rf "$EHFDI_VENV"
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
      echo "bootstrap: installing Debian's python3-venv" >&2
      apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv python3-pip >/dev/null
      _make_venv || { echo "bootstrap: cannot create a virtual environment with $_py" >&2; exit 1; }
    else
      echo "bootstrap: '$_py -m venv' failed; install python3-venv (sudo apt-get install python3-venv)" >&2
      exit 1
    fi
  fi
fi

_stamp="$EHFDI_VENV/.ehfdi-installed"
_want="$(cd "$EHFDI_ROOT" && cat pyproject.toml | sha256sum | cut -c1-16)"
if [ ! -f "$_stamp" ] || [ "$(cat "$_stamp")" != "$_want" ]; then
  _log="$EHFDI_VENV/install.log"
  _start=$SECONDS
  echo "bootstrap: installing ehfdi and its dependencies into $EHFDI_VENV (about a minute; log: $_log)" >&2
  _pip=("$EHFDI_VENV/bin/python" -m pip install --disable-pip-version-check --no-input)
  if ! { "${_pip[@]}" --upgrade pip && "${_pip[@]}" -e "$EHFDI_ROOT[dev]"; } >"$_log" 2>&1 \
     || ! "$EHFDI_VENV/bin/python" -c "import service, sim_node, dbc, can, cantools, numba, mcap" >>"$_log" 2>&1; then
    echo "bootstrap: install failed; the last lines of $_log:" >&2
    tail -n 25 "$_log" >&2
    exit 1
  fi
  echo "bootstrap: compiling the numerical kernels (numba, cached for later runs)" >&2
  if ! "$EHFDI_VENV/bin/python" -c "import service.pipeline, sim_node.simulator, service.recording.reader" \
       >>"$_log" 2>&1; then
    echo "bootstrap: compiling the kernels failed; the last lines of $_log:" >&2
    tail -n 25 "$_log" >&2
    exit 1
  fi
  echo "$_want" > "$_stamp"
  echo "bootstrap: ready after $((SECONDS - _start)) s" >&2
fi
# The compiled per-sample path (docs/performance.md): built when its sources changed since
# the last build (a no-op otherwise); a failed build leaves the interpreted path running.
if ! "$EHFDI_VENV/bin/python" "$EHFDI_ROOT/scripts/build_compiled.py" --if-stale >&2; then
  echo "bootstrap: the compiled per-sample path did not build; running interpreted" >&2
fi
export PATH="$EHFDI_VENV/bin:$PATH"
