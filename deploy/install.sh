#!/usr/bin/env bash
# Install carmi on the robot (Debian, as root, from a checkout of the repository):
#
#   sudo deploy/install.sh            # robot name "carmi"
#   sudo CARMI_ROBOT=carmi2 deploy/install.sh
#   sudo CARMI_IRCAM_USB=0c45:6366 deploy/install.sh   # the IR camera's USB ids (lsusb)
#
# It creates the system user `carmi`, a venv under /opt/carmi with carmi installed in it,
# /etc/carmi/ (router and session configs, fresh random passwords, carmi.env), copies the
# systemd units from deploy/systemd/ and the udev rules from deploy/udev/ (the sensor board's
# /dev/carmi-board, the depth cameras' USB access, and with CARMI_IRCAM_USB the IR camera's
# /dev/carmi-ircam), reloads systemd and udev and enables carmi.target. Running it again
# upgrades the code, units and rules but keeps /etc/carmi as it is (passwords included).
#
# For a dry run into a directory: DESTDIR=/tmp/root CARMI_SKIP_USER=1 CARMI_SKIP_VENV=1 \
#   CARMI_SKIP_SYSTEMCTL=1 deploy/install.sh
set -euo pipefail

REPO=$(cd "$(dirname "$0")/.." && pwd)
ROOT=${DESTDIR:-}
PREFIX=/opt/carmi
ETC=/etc/carmi
UNITS=/etc/systemd/system
ROBOT=${CARMI_ROBOT:-carmi}
PYTHON=${PYTHON:-python3}

say() { printf 'carmi install: %s\n' "$*"; }

new_password() { "$PYTHON" -c 'import secrets; print(secrets.token_hex(16))'; }

# The group owns /etc/carmi and the secrets in it; root owns them so the services cannot rewrite them.
owner_group() {
  if getent group carmi >/dev/null; then chgrp carmi "$@"; fi
}

create_user() {
  if id carmi >/dev/null 2>&1; then return; fi
  say "creating system user carmi"
  useradd --system --user-group --home-dir /var/lib/carmi --no-create-home \
    --shell /usr/sbin/nologin carmi
}

install_code() {
  say "venv and code in $ROOT$PREFIX"
  install -d -m 0755 "$ROOT$PREFIX"
  "$PYTHON" -m venv "$ROOT$PREFIX/venv"
  "$ROOT$PREFIX/venv/bin/pip" install --quiet --upgrade "$REPO"
}

install_schemas() {
  # The codec reads the schemas at run time (CARMI_SCHEMAS in carmi.env points here).
  install -d -m 0755 "$ROOT$PREFIX/schemas"
  install -m 0644 "$REPO"/schemas/*.json "$ROOT$PREFIX/schemas/"
}

install_configs() {
  local etc="$ROOT$ETC"
  install -d -m 0750 "$etc" "$etc/tls"
  owner_group "$etc" "$etc/tls"
  if [[ ! -e "$etc/zenoh-credentials.txt" ]]; then
    say "new passwords for the users services and monitor"
    local services_pw monitor_pw
    services_pw=$(new_password)
    monitor_pw=$(new_password)
    (umask 027 && printf 'services:%s\nmonitor:%s\n' "$services_pw" "$monitor_pw" \
      >"$etc/zenoh-credentials.txt")
    sed "s/CHANGE-ME/$services_pw/" "$REPO/deploy/zenoh/zenoh.json5" >"$etc/zenoh.json5"
    sed "s/CHANGE-ME/$monitor_pw/" "$REPO/deploy/zenoh/monitor.json5" >"$etc/monitor.json5"
    chmod 0640 "$etc/zenoh-credentials.txt" "$etc/zenoh.json5" "$etc/monitor.json5"
    owner_group "$etc/zenoh-credentials.txt" "$etc/zenoh.json5" "$etc/monitor.json5"
  fi
  for name in router.json5 router-tls.json5; do
    [[ -e "$etc/$name" ]] || install -m 0640 "$REPO/deploy/zenoh/$name" "$etc/$name"
    owner_group "$etc/$name"
  done
  # Each service's parameters (the units pass --config /etc/carmi/<service>.toml): the
  # shipped defaults the first time, the builder's edits kept afterwards.
  for svc in ircam depthcam airmt kinect ultrasonic locker decider statemachine; do
    [[ -e "$etc/$svc.toml" ]] || install -m 0644 "$REPO/services/$svc/config.toml" "$etc/$svc.toml"
  done
  if [[ ! -e "$etc/carmi.env" ]]; then
    printf 'CARMI_ROBOT=%s\nCARMI_SCHEMAS=%s/schemas\n' "$ROBOT" "$PREFIX" >"$etc/carmi.env"
    chmod 0644 "$etc/carmi.env"
  fi
}

install_units() {
  say "systemd units in $ROOT$UNITS"
  install -d -m 0755 "$ROOT$UNITS"
  install -m 0644 "$REPO"/deploy/systemd/carmi-*.service "$REPO"/deploy/systemd/carmi.target \
    "$ROOT$UNITS/"
}

install_udev() {
  local rules="$ROOT/etc/udev/rules.d"
  say "udev rules in $rules"
  install -d -m 0755 "$rules"
  install -m 0644 "$REPO/deploy/udev/99-carmi-board.rules" "$REPO/deploy/udev/99-carmi-cameras.rules" \
    "$rules/"
  local usb=${CARMI_IRCAM_USB:-}
  if [[ -n "$usb" ]]; then
    if [[ ! "$usb" =~ ^[0-9a-fA-F]{4}:[0-9a-fA-F]{4}$ ]]; then
      say "CARMI_IRCAM_USB=$usb: expected vendor:product, four hex digits each (lsusb)" >&2
      exit 2
    fi
    sed -e "s/@VENDOR@/${usb%%:*}/" -e "s/@PRODUCT@/${usb##*:}/" \
      "$REPO/deploy/udev/99-carmi-ircam.rules.in" >"$rules/99-carmi-ircam.rules"
    chmod 0644 "$rules/99-carmi-ircam.rules"
  elif [[ ! -e "$rules/99-carmi-ircam.rules" ]]; then
    say "no CARMI_IRCAM_USB=vendor:product: no /dev/carmi-ircam yet (docs/cameras.md)"
  fi
}

reload_udev() {
  udevadm control --reload && udevadm trigger || say "udev not reloaded: replug the cameras"
}

enable_target() {
  systemctl daemon-reload
  systemctl enable carmi.target
  say "enabled carmi.target: start it now with 'systemctl start carmi.target'"
}

main() {
  [[ -n "${CARMI_SKIP_USER:-}" ]] || create_user
  [[ -n "${CARMI_SKIP_VENV:-}" ]] || install_code
  install_schemas
  install_configs
  install_units
  install_udev
  [[ -n "${CARMI_SKIP_SYSTEMCTL:-}" ]] || reload_udev
  [[ -n "${CARMI_SKIP_SYSTEMCTL:-}" ]] || enable_target
  say "the monitor password is in $ETC/monitor.json5 (copy that file to the watching machine)"
}

main "$@"
