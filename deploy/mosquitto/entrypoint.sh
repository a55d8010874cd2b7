#!/bin/sh
# Starts SkyRelay's broker: the repository's mosquitto.conf and acl, a password file
# written from the environment, and the listener port from the environment.
#
#   SKYRELAY_MQTT_PORT              listener port (default 1883)
#   SKYRELAY_MQTT_GCS_PASSWORD      password of user "gcs"    (default gcs-demo)
#   SKYRELAY_MQTT_VIEWER_PASSWORD   password of user "viewer" (default viewer-demo)
#   SKYRELAY_MQTT_REPLAY_PASSWORD   password of user "replay" (default replay-demo)
#   SKYRELAY_MQTT_RUN_DIR           where the runtime config and password file go
#                                   (default /mosquitto/data, the image's data volume)
#
# Runs with the image's own /bin/sh (busybox) and with dash; needs mosquitto and
# mosquitto_passwd on PATH.
set -eu

here=$(cd "$(dirname "$0")" && pwd)
run=${SKYRELAY_MQTT_RUN_DIR:-/mosquitto/data}
port=${SKYRELAY_MQTT_PORT:-1883}

case $port in
    '' | *[!0-9]*) echo "entrypoint.sh: SKYRELAY_MQTT_PORT must be a port number, got '$port'" >&2; exit 2 ;;
esac

mkdir -p "$run"
umask 077
passwd_file="$run/passwd"
rm -f "$passwd_file"
touch "$passwd_file"
for user in gcs viewer replay; do
    case $user in
        gcs) password=${SKYRELAY_MQTT_GCS_PASSWORD:-gcs-demo} ;;
        viewer) password=${SKYRELAY_MQTT_VIEWER_PASSWORD:-viewer-demo} ;;
        replay) password=${SKYRELAY_MQTT_REPLAY_PASSWORD:-replay-demo} ;;
    esac
    if [ -z "$password" ]; then
        echo "entrypoint.sh: the password of MQTT user '$user' is empty" >&2
        exit 2
    fi
    mosquitto_passwd -b "$passwd_file" "$user" "$password"
done

# a private copy of the ACL, owned by the broker's user like the password file (Mosquitto
# warns about, and newer versions refuse, such files when others can read them)
cp "$here/acl" "$run/acl"

conf="$run/mosquitto.conf"
{
    echo "listener $port"
    # stay whoever started us: the image runs as user mosquitto; as root (a native run)
    # the broker would otherwise switch to "mosquitto", who cannot read a private run dir
    echo "user $(id -un)"
    cat "$here/mosquitto.conf"
    echo "password_file $passwd_file"
    echo "acl_file $run/acl"
} > "$conf"

echo "entrypoint.sh: mosquitto on port $port, users gcs, viewer, replay, ACL from $here/acl" >&2
exec mosquitto -c "$conf"
