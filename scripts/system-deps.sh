#!/usr/bin/env bash
# Debian packages the tests use: speech synthesis and audio tools, PortAudio and a sound
# server for the microphone driver's tests, and a headless browser.
set -euo pipefail
packages=(espeak-ng sox chromium libportaudio2 pulseaudio pulseaudio-utils libasound2-plugins alsa-utils)
missing=()
for p in "${packages[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
  echo "installing Debian packages: ${missing[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
  echo "missing Debian packages: ${missing[*]}" >&2
  echo "install them with: sudo apt-get install ${missing[*]}" >&2
  echo "(tests that need them are skipped, saying why)" >&2
fi
