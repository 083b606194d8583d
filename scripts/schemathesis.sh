#!/usr/bin/env bash
# Runs schemathesis (pinned, from PyPI, in a venv in the user's cache, shared by every checkout of
# this project on the machine as cargo's registry is) against the live service: the
# binary given as $1 (default target/debug/workcell) serving the demo cell on a loopback port.
# Fails when schemathesis reports a failure or when the server is not alive afterwards.
set -euo pipefail
BIN=${1:-target/debug/workcell}
PORT=${ST_PORT:-18080}
if [ ! -x "$BIN" ]; then
  echo "schemathesis: no $BIN (cargo test --tests builds it)" >&2
  exit 1
fi
ST_VERSION=4.32.5
VENV=${WORKCELL_SCHEMATHESIS_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/workcell/schemathesis-$ST_VERSION}
if [ ! -x "$VENV/bin/schemathesis" ] || ! "$VENV/bin/schemathesis" --version 2>/dev/null | grep -q "$ST_VERSION"; then
  echo "schemathesis: installing schemathesis==$ST_VERSION into $VENV"
  mkdir -p "$(dirname "$VENV")"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check "schemathesis==$ST_VERSION"
fi
LOG=target/schemathesis-server.log
# A fresh journal, so GET /v1/journal is exercised with the rows the run itself writes.
JOURNAL=target/schemathesis-journal.sqlite
rm -f "$JOURNAL" "$JOURNAL-wal" "$JOURNAL-shm"
# A crash of the server leaves a core file here, and its threads' stacks are printed below (gdb).
CORE_DIR=target/schemathesis-core
rm -rf "$CORE_DIR"; mkdir -p "$CORE_DIR"
ulimit -c unlimited 2>/dev/null || true
BIN_ABS=$(realpath "$BIN")
CELL_ABS=$(realpath calibration/cells/demo.toml)
JOURNAL_ABS="$PWD/$JOURNAL"
(cd "$CORE_DIR" && exec "$BIN_ABS" serve --cell "$CELL_ABS" --bind "127.0.0.1:$PORT" --journal "$JOURNAL_ABS") 2>"$LOG" &
SRV=$!
trap 'kill $SRV 2>/dev/null || true' EXIT
for _ in $(seq 1 100); do
  if curl -fs "http://127.0.0.1:$PORT/healthz" >/dev/null 2>&1; then break; fi
  if ! kill -0 $SRV 2>/dev/null; then echo "schemathesis: server exited at start" >&2; cat "$LOG" >&2; exit 1; fi
  sleep 0.1
done
# Settings (checks, statuses, volume) are in schemathesis.toml.
set +e
"$VENV/bin/schemathesis" run openapi.yaml --url "http://127.0.0.1:$PORT" --no-color
RC=$?
set -e
if ! kill -0 $SRV 2>/dev/null; then
  echo "schemathesis: the server died during the run; last log lines:" >&2
  tail -20 "$LOG" >&2
  core=$(ls "$CORE_DIR"/core* 2>/dev/null | head -1)
  if [ -n "$core" ] && command -v gdb >/dev/null; then
    echo "schemathesis: the server's threads at the crash ($core):" >&2
    timeout 120 gdb -batch -ex "thread apply all bt 20" "$BIN" "$core" 2>&1 | grep -v "^\[New LWP" | head -300 >&2
  fi
  exit 1
fi
if ! curl -fs "http://127.0.0.1:$PORT/healthz" >/dev/null; then
  echo "schemathesis: the server stopped answering" >&2
  exit 1
fi
exit $RC
