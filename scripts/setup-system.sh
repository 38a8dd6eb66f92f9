#!/usr/bin/env sh
# System packages the test suite needs beyond PyPI: headless Chromium renders the HTML report
# in a test (Debian package "chromium"). Installs it only when missing; needs root or sudo.
set -e
if command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then
  exit 0
fi
if command -v apt-get >/dev/null 2>&1; then
  SUDO=""
  [ "$(id -u)" = 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
else
  echo "setup-system: please install Chromium (needed by tests/evaluation/test_report.py)" >&2
  exit 1
fi
