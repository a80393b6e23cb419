#!/usr/bin/env bash
# Starts a throw-away PostgreSQL server on 127.0.0.1 for the optuna multi-worker test and prints
# its URL on stdout (the last line). Installs Debian's postgresql when its binaries are missing.
#   url=$(.ci/postgres.sh start /tmp/pg)   ...   .ci/postgres.sh stop /tmp/pg
set -euo pipefail
action=${1:?start or stop}
dir=${2:?a scratch folder}
port=${PGPORT_SEQMARL:-55432}
user=seqmarl_pg

bindir() {
    local found
    found=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)
    if [ -z "$found" ]; then
        echo "installing postgresql from Debian's packages" >&2
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq >&2 && apt-get install -y -qq postgresql >&2
        found=$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -n 1)
    fi
    echo "$found"
}

# initdb and postgres refuse to run as root: run them as an unprivileged user.
as_user() {
    if [ "$(id -u)" -eq 0 ]; then
        id -u "$user" >/dev/null 2>&1 || useradd --system --no-create-home --shell /usr/sbin/nologin "$user"
        runuser -u "$user" -- "$@"
    else
        "$@"
    fi
}

bin=$(bindir)
case "$action" in
start)
    mkdir -p "$dir"
    [ "$(id -u)" -eq 0 ] && { id -u "$user" >/dev/null 2>&1 || useradd --system --no-create-home --shell /usr/sbin/nologin "$user"; chown "$user" "$dir"; }
    as_user "$bin/initdb" -D "$dir/data" -U postgres --auth=trust >"$dir/initdb.log" 2>&1
    as_user "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w \
        -o "-c listen_addresses=127.0.0.1 -p $port -k $dir -c max_connections=50" start >&2
    as_user "$bin/createdb" -h 127.0.0.1 -p "$port" -U postgres optuna >&2
    echo "postgresql://postgres@127.0.0.1:$port/optuna"
    ;;
stop)
    as_user "$bin/pg_ctl" -D "$dir/data" -m fast stop >&2 || true
    ;;
*)
    echo "usage: $0 start|stop DIR" >&2
    exit 2
    ;;
esac
