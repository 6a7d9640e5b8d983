# Sourced by the set-up scripts: `apt_ensure LOG_PREFIX PKG...` installs the Debian packages
# that are not installed yet (with sudo unless root), and nothing when all are.
apt_ensure() {
    local prefix=$1
    shift
    local missing=() pkg sudo=""
    for pkg in "$@"; do
        dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
    done
    ((${#missing[@]})) || return 0
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    printf '%s: installing Debian packages: %s\n' "$prefix" "${missing[*]}" >&2
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}
