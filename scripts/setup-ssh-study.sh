#!/usr/bin/env bash
# Sets up a study over SSH on this server, as root: the study account, its data folder, the study config, read
# access to the whole install (interpreter and venv) for the account, its SSH keys (in a root-owned folder outside
# the account's home, so that the account cannot change who logs in) and the sshd block, then reloads sshd.
#
# It fails closed: every argument and key is checked before anything changes; the new keys file and sshd block
# are built beside the old ones, checked with `sshd -t` and `sshd -T -C user=ACCOUNT,...` against the server's
# whole configuration (the main sshd_config, with the new block where its Include puts it), and only then moved
# into place (rename); on any failure it exits non-zero and the previous block and keys stay as they were.
# Nothing it prints is needed to finish the set-up. Idempotent: run it again after adding keys or reinstalling.
#
# EVOROBOGAMI_SETUP_ROOT=DIR (the tests set it): every default path is taken under DIR instead of /, and
# --account must be given, so that an option left out can never reach a live study.
set -euo pipefail
umask 022  # the folders it makes (mkdir -p) writable by root alone, whatever the caller's umask

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ARGS=("$@")
BASE="${EVOROBOGAMI_SETUP_ROOT:-}"
if [ -n "$BASE" ]; then BASE="$(realpath -m "$BASE")"; fi
ACCOUNT=study
ACCOUNT_GIVEN=0
INSTALL="$ROOT/.venv"
DATA="$BASE/srv/evorobogami/study-data"
CONFIG="$BASE/srv/evorobogami/study.toml"
KEYS="$BASE/etc/evorobogami/authorized_keys"
SSHD_BLOCK="$BASE/etc/ssh/sshd_config.d/evorobogami.conf"
SSHD_MAIN="$BASE/etc/ssh/sshd_config"
SSHD="$(command -v sshd || echo /usr/sbin/sshd)"
SHARED_KEYS=()
PARTICIPANT_KEYS=()
REMOVE=0
RELOAD=1
GIVEN=()   # the options given, for --remove's check
HEADER_PREFIX="# Written by scripts/setup-ssh-study.sh for the account"
LEGACY_GRANTS=.evorobogami-grants  # where set-ups before the record kept their ACL grants (in the home)

DEFAULTS=("$ACCOUNT" "$INSTALL" "$DATA" "$CONFIG" "$KEYS" "$SSHD_BLOCK" "$SSHD_MAIN")
usage() {
  local ACCOUNT="${DEFAULTS[0]}" INSTALL="${DEFAULTS[1]}" DATA="${DEFAULTS[2]}" CONFIG="${DEFAULTS[3]}" \
        KEYS="${DEFAULTS[4]}" SSHD_BLOCK="${DEFAULTS[5]}" SSHD_MAIN="${DEFAULTS[6]}"
  cat <<EOF
Usage: sudo $0 [options]

  --account NAME          the study account (default: $ACCOUNT); created if missing
  --install DIR           the virtual environment EvoRobogami is installed in (default: $INSTALL).
                          Make one with
                            python3 -m venv DIR
                            DIR/bin/pip install -c $ROOT/requirements/constraints.txt $ROOT
                          (scripts/bootstrap.sh makes $ROOT/.venv, an editable install: that one
                          reads this checkout, so the checkout must stay, and be readable, while the
                          study runs; a plain install as above copies the project into DIR)
  --data DIR              the study data folder, owned by the account, mode 0700 (default: $DATA)
  --config FILE           the study config the sshd block names; created if missing, root-owned,
                          readable by the account (default: $CONFIG)
  --key FILE.pub          a key that may log in to the shared account, which asks for the
                          participant ID (repeatable)
  --participant-key ID=FILE.pub
                          a key fixed to one participant ID: no prompt (repeatable). An account
                          holds either shared keys or participant keys, not both.
  --keys DIR              the root-owned folder of the keys sshd reads: DIR/ACCOUNT, and the set-up's
                          record of what it made, DIR/ACCOUNT.setup (default: $KEYS)
  --sshd-config FILE      the sshd block this script writes (default: $SSHD_BLOCK)
  --sshd-main FILE        the server's main sshd config, which must Include the block; the check runs
                          against it, the reload reads its PidFile (default: $SSHD_MAIN)
  --no-reload             write and check, but do not reload sshd (then: sudo systemctl reload ssh,
                          or sudo kill -HUP "\$(cat /run/sshd.pid)")
  --remove                undo it: remove the account if the set-up made it (and its home), its keys,
                          its sshd block and the read access granted to it; the data folder and the
                          config are kept (they are the study's record): the ones this set-up made
                          are handed to the user who ran sudo (SUDO_USER; root without sudo)
  -h, --help              this text
EOF
}

die() { echo "setup-ssh-study: $*" >&2; exit 2; }
say() { echo "setup-ssh-study: $*" >&2; }

value() {  # value OPTION "$#" VALUE: the option's value, or one line and exit 2
  [ "$2" -ge 2 ] && [ -n "$3" ] || die "$1 needs a value"
}
while [ "$#" -gt 0 ]; do
  case "$1" in
    --account|--install|--data|--config|--key|--participant-key|--keys|--sshd-config|--sshd-main)
      value "$1" "$#" "${2:-}"; GIVEN+=("$1") ;;
  esac
  case "$1" in
    --account) ACCOUNT="$2"; ACCOUNT_GIVEN=1; shift 2 ;;
    --install) INSTALL="$2"; shift 2 ;;
    --data) DATA="$2"; shift 2 ;;
    --config) CONFIG="$2"; shift 2 ;;
    --key) SHARED_KEYS+=("$2"); shift 2 ;;
    --participant-key) PARTICIPANT_KEYS+=("$2"); shift 2 ;;
    --keys) KEYS="$2"; shift 2 ;;
    --sshd-config) SSHD_BLOCK="$2"; shift 2 ;;
    --sshd-main) SSHD_MAIN="$2"; shift 2 ;;
    --no-reload) RELOAD=0; shift ;;
    --remove) REMOVE=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) die "unknown option '$1' (--help lists them)" ;;
  esac
done

# ------------------------------------------------------------------ checks: nothing changes before they all pass
if [ "$(id -u)" -ne 0 ]; then
  die "must run as root (it creates the account '$ACCOUNT' and sets owners and permissions): sudo $0 ${ARGS[*]}"
fi
[ -z "$BASE" ] || [ "$ACCOUNT_GIVEN" -eq 1 ] || die "EVOROBOGAMI_SETUP_ROOT is set: give --account"
[[ "$ACCOUNT" =~ ^[a-z_][a-z0-9_-]{0,31}$ ]] || die "--account '$ACCOUNT' is not a valid account name"
[ "$ACCOUNT" != root ] || die "--account root: use a dedicated account for participants"
for tool in useradd usermod userdel runuser getent ssh-keygen pkill flock; do
  command -v "$tool" >/dev/null || die "'$tool' is missing (Debian: apt-get install passwd util-linux openssh-client procps)"
done
[ -x "$SSHD" ] || die "no sshd on this server (Debian: apt-get install openssh-server)"
# A symbolic link as given is refused rather than resolved: the script would write, chown and chmod its target.
for path in "$DATA" "$CONFIG" "$KEYS" "$SSHD_BLOCK"; do
  [ ! -L "$path" ] || die "'$path' is a symbolic link: give the path itself"
done
INSTALL="$(realpath -m "$INSTALL")"; DATA="$(realpath -m "$DATA")"; CONFIG="$(realpath -m "$CONFIG")"
KEYS="$(realpath -m "$KEYS")"; SSHD_BLOCK="$(realpath -m "$SSHD_BLOCK")"; SSHD_MAIN="$(realpath -m "$SSHD_MAIN")"
KEYS_FILE="$KEYS/$ACCOUNT"
RECORD="$KEYS/$ACCOUNT.setup"
APP="$INSTALL/bin/evorobogami"
PY="$INSTALL/bin/python"
for path in "$INSTALL" "$DATA" "$CONFIG" "$KEYS" "$SSHD_BLOCK"; do  # they go into sshd_config and authorized_keys
  [[ ! "$path" =~ [[:space:]\"\'\\,%#] ]] ||
    die "'$path': choose a path without spaces, quotes, commas, backslashes, % or #"
done
[ -f "$SSHD_MAIN" ] || die "--sshd-main $SSHD_MAIN: no such file (the server's main sshd config)"
# One set-up or removal at a time per sshd configuration: two at once would each build from the same old keys
# file and the second rename would drop the first one's keys.
exec 9<"$(dirname "$SSHD_MAIN")"
flock -w 300 9 || die "another set-up of $(dirname "$SSHD_MAIN") is running: try again when it ends"
case "$(basename "$SSHD_BLOCK")" in .*) die "--sshd-config $SSHD_BLOCK: a hidden file is never included" ;; esac

# The keys folder and every folder above it: root's, and writable by nobody else (else another user, the account
# among them, could put its own keys file there; sshd's StrictModes refuses such a path too).
dir="$KEYS"
while :; do
  if [ -e "$dir" ]; then
    [ -d "$dir" ] && [ ! -L "$dir" ] || die "--keys $KEYS: $dir is not a folder"
    read -r owner mode < <(stat -c '%u %a' "$dir")
    [ "$owner" -eq 0 ] && (( (8#$mode & 8#022) == 0 )) ||
      die "--keys $KEYS: $dir is not root's alone (owner uid $owner, mode $mode): choose a folder only root can write, with every folder above it"
  fi
  [ "$dir" != / ] || break
  dir="$(dirname "$dir")"
done

# The block file: absent, empty, or one this script wrote for this account (also one printed by the script's
# earlier versions, which began with "Match User ACCOUNT").
block_is_ours() {
  [ ! -s "$SSHD_BLOCK" ] && return 0
  local first
  first="$(head -n 1 "$SSHD_BLOCK")"
  [ "$first" = "$HEADER_PREFIX $ACCOUNT" ] || [ "$first" = "Match User $ACCOUNT" ]
}

reload_sshd() {  # HUP the sshd that runs with SSHD_MAIN (what `systemctl reload ssh` does after its own sshd -t)
  local checked pidfile pid
  checked="$("$SSHD" -t -f "$SSHD_MAIN" 2>&1)" || {
    say "not reloading sshd: its configuration does not pass sshd -t: $(echo "$checked" | tail -n 1)"; return 1; }
  pidfile="$("$SSHD" -T -f "$SSHD_MAIN" -C "user=root,host=localhost,addr=127.0.0.1" 2>/dev/null |
             awk '$1 == "pidfile" {print $2}')"
  pid="$(cat "$pidfile" 2>/dev/null || true)"
  if [[ "$pid" =~ ^[0-9]+$ ]] && [ "$(realpath "/proc/$pid/exe" 2>/dev/null)" = "$(realpath "$SSHD")" ]; then
    kill -HUP "$pid"
    say "reloaded sshd (pid $pid)"
  else
    say "sshd is not running (no sshd pid in ${pidfile:-its PidFile}): the configuration applies when it starts"
  fi
}

if [ "$REMOVE" -eq 1 ]; then
  for option in "${GIVEN[@]}"; do
    case "$option" in
      --account|--keys|--sshd-config|--sshd-main) ;;
      *) die "--remove takes --account, --keys, --sshd-config, --sshd-main and --no-reload, not $option (it undoes what the set-up recorded in $RECORD)" ;;
    esac
  done
  exists=0; getent passwd "$ACCOUNT" >/dev/null && exists=1
  [ "$exists" -eq 1 ] || [ -e "$RECORD" ] || die "--remove: there is no account '$ACCOUNT' and no record $RECORD"
  if [ -e "$RECORD" ]; then
    [ "$(stat -c '%u' "$RECORD")" -eq 0 ] && [ ! -L "$RECORD" ] || die "$RECORD is not root's: not following it"
  fi
  if [ -e "$SSHD_BLOCK" ] && ! block_is_ours; then
    die "$SSHD_BLOCK was not written for $ACCOUNT by this script: give the block's --sshd-config"
  fi
  home=""; [ "$exists" -eq 0 ] || home="$(getent passwd "$ACCOUNT" | cut -d: -f6)"
  # 1. The account's ACL grants back; then the account (so that nobody logs in as it while the block goes).
  {
    [ ! -f "$RECORD" ] || sed -n 's/^grant //p' "$RECORD"
    # (only root's own file: the account owns its home and could write one of its own)
    [ -z "$home" ] || [ ! -f "$home/$LEGACY_GRANTS" ] || [ -L "$home/$LEGACY_GRANTS" ] ||
      [ "$(stat -c %u "$home/$LEGACY_GRANTS")" -ne 0 ] || sed 's/^\(.\):/\1 /' "$home/$LEGACY_GRANTS"
  } | while read -r kind path; do
    [ -e "$path" ] || continue
    if [ "$kind" = x ]; then setfacl -x "u:$ACCOUNT" "$path" 2>/dev/null || true
    else setfacl -R -x "u:$ACCOUNT" "$path" 2>/dev/null || true; fi
  done
  kept=()
  if [ "$exists" -eq 1 ]; then
    if [ ! -e "$RECORD" ] || grep -qx 'account made' "$RECORD"; then  # no record: a set-up from before records
      pkill -KILL -u "$ACCOUNT" 2>/dev/null || true  # its sessions' processes, if any are left
      if userdel --remove "$ACCOUNT" 2>/dev/null; then
        say "removed the account $ACCOUNT and its home"
      else  # userdel leaves a home that is not the account's (a link to elsewhere, say) and may still remove it
        ! getent passwd "$ACCOUNT" >/dev/null || userdel "$ACCOUNT"
        say "removed the account $ACCOUNT"
        [ ! -e "$home" ] || kept+=("$home (userdel did not remove it: not a folder of the account's)")
      fi
    else
      kept+=("the account $ACCOUNT (it was there before the set-up)")
    fi
  fi
  # 2. Its keys and its sshd block; reload sshd if its configuration is still valid without them.
  rm -f "$KEYS_FILE"
  if [ -e "$SSHD_BLOCK" ]; then
    rm -f "$SSHD_BLOCK"
    say "removed $SSHD_BLOCK and $KEYS_FILE"
  fi
  # 3. What the set-up made for the account, handed to whoever ran sudo (its files would belong to a uid that
  # nobody has, and that the next account made would inherit); anything else is left as it is.
  KEEPER="${SUDO_USER:-root}"
  getent passwd "$KEEPER" >/dev/null || KEEPER=root
  KEEPER_GROUP="$(id -gn "$KEEPER")"
  handed=()
  if [ -f "$RECORD" ]; then
    while read -r kind path; do
      [ -e "$path" ] || [ -L "$path" ] || continue
      # Never through a link: a path the record names that is now a link, or lies under one, is left as it is.
      if [ -L "$path" ] || [ "$(realpath -m "$path")" != "$path" ]; then
        kept+=("$path (now a symbolic link or under one: not followed, left as it is)"); continue
      fi
      case "$kind" in
        data) chown -R -P "$KEEPER:$KEEPER_GROUP" "$path"; handed+=("$path") ;;
        config) chown -h "$KEEPER:$KEEPER_GROUP" "$path"; handed+=("$path") ;;
        kept-data) kept+=("$path (there before the set-up: left as it is, its files still the removed account's uid)") ;;
        kept-config) chgrp -h root "$path"; kept+=("$path (there before the set-up: left as it is, its group now root)") ;;
      esac
    done < "$RECORD"
    rm -f "$RECORD"
  else
    kept+=("its data folder and config, wherever they are (no record $RECORD of what a set-up made): left as they are")
  fi
  [ ${#handed[@]} -eq 0 ] || say "kept ${handed[*]}, now owned by $KEEPER"
  for item in "${kept[@]}"; do say "kept $item"; done
  [ "$RELOAD" -eq 0 ] || reload_sshd || exit 1
  exit 0
fi

[ ${#SHARED_KEYS[@]} -eq 0 ] || [ ${#PARTICIPANT_KEYS[@]} -eq 0 ] ||
  die "give --key (shared account, ID prompt) or --participant-key (one key per ID), not both: the sshd block differs"
[ -x "$APP" ] && [ -x "$PY" ] ||
  die "--install $INSTALL: no $APP (make it first: python3 -m venv $INSTALL && $INSTALL/bin/pip install -c $ROOT/requirements/constraints.txt $ROOT)"
home="$(getent passwd "$ACCOUNT" | cut -d: -f6)" || home="/home/$ACCOUNT"  # useradd's default for a new one
home="$(realpath -m "$home")"
case "$CONFIG/" in "$DATA"/*) die "--config $CONFIG is inside --data $DATA, which the account owns: it could change the study protocol" ;; esac
# The data folder becomes the account's (chown, chmod 0700): never one above the server's own files (a mistyped
# --data /etc or /srv), nor someone else's folder.
for path in "$KEYS" "$SSHD_BLOCK" "$SSHD_MAIN" "$INSTALL"; do
  case "$path/" in "$DATA"/*) die "--data $DATA holds $path: give the study's own folder" ;; esac
done
if [ -d "$DATA" ]; then
  owner="$(stat -c %U "$DATA")"
  [ "$owner" = root ] || [ "$owner" = "$ACCOUNT" ] ||
    die "--data $DATA belongs to $owner: give a new folder, or one of root's or $ACCOUNT's"
  if [ "$owner" = root ]; then  # an existing folder of root's: the study's own, deep enough to be nothing else's
    case "$DATA/" in
      /*/*/*/) case "$DATA/" in /usr/*|/var/*|/etc/*|/boot/*|/opt/*|/lib*|/bin/*|/sbin/*|/proc/*|/sys/*|/dev/*|/root/*)
                 die "--data $DATA is a folder of the system's: give a new folder (the script makes it)" ;; esac ;;
      *) die "--data $DATA is an existing folder near / (fewer than three levels down): give a new folder (the script makes it)" ;;
    esac
  fi
fi
# An existing account is taken over (its password and shell set): never root under another name, a system account
# or an administrator.
if getent passwd "$ACCOUNT" >/dev/null; then
  uid="$(id -u "$ACCOUNT")"
  uid_min="$(awk '$1 == "UID_MIN" {print $2}' /etc/login.defs 2>/dev/null || true)"; uid_min="${uid_min:-1000}"
  [ "$uid" -ge "$uid_min" ] ||
    die "--account $ACCOUNT is a system account (uid $uid, below UID_MIN $uid_min): use a dedicated account for participants"
  for group in $(id -nG "$ACCOUNT"); do
    case "$group" in root|sudo|wheel|admin|adm) die "--account $ACCOUNT is in the group $group: use a dedicated account for participants" ;; esac
  done
fi
for path in "$DATA" "$CONFIG" "$INSTALL"; do  # userdel --remove would take them with the home (and the account owns it)
  case "$path/" in "$home"/*) die "'$path' is inside $ACCOUNT's home $home: choose a folder outside it" ;; esac
done
# The install runs as root here (the checks below) and as the account over SSH: a file of the account's in it
# would let the account run its own code as root.
if getent passwd "$ACCOUNT" >/dev/null; then
  owned="$(find "$INSTALL" -user "$ACCOUNT" -print -quit 2>/dev/null || true)"
  [ -z "$owned" ] || die "--install $INSTALL: $owned belongs to $ACCOUNT, which could change what root runs here"
fi

# Python: isolated (-I: no current folder, no PYTHON* variables, no user site) and from /, so that a checkout's
# own evorobogami/ folder is never found first.
py() { (cd / && "$PY" -I "$@"); }

# The keys, each read and checked now: the first key of each file, as "type blob [comment]".
TMP="$(mktemp -d)"
PLACING=()
trap 'rm -rf "$TMP"; rm -f "${PLACING[@]}"' EXIT
key_line() {  # key_line FILE OPTION: the file's first key, checked alone with ssh-keygen
  local file="$1" line
  [ -f "$file" ] && [ -r "$file" ] || die "$2 $file: cannot read the public key file"
  [ -s "$file" ] || die "$2 $file: the file is empty"
  ! grep -q 'PRIVATE KEY' "$file" || die "$2 $file: this is a private key; give the public one (.pub)"
  [ "$(grep -c -v -e '^#' -e '^[[:space:]]*$' "$file")" -le 1 ] ||
    die "$2 $file: the file holds several lines; give one key per file (one $2 each)"
  line="$(grep -v -e '^#' -e '^[[:space:]]*$' "$file" | head -n 1 | tr -d '\r')"
  [[ "$line" =~ ^(ssh-|ecdsa-|sk-)[A-Za-z0-9@._-]+\ [A-Za-z0-9+/]+=*(\ [[:print:]]*)?$ ]] ||
    die "$2 $file: not an SSH public key (a line 'ssh-ed25519 AAAA... comment')"
  printf '%s\n' "$line" > "$TMP/key.pub"
  ssh-keygen -l -f "$TMP/key.pub" >/dev/null 2>&1 || die "$2 $file: not an SSH public key (ssh-keygen -l cannot read it)"
  printf '%s\n' "$line"
}
NEW_SHARED=(); NEW_PARTICIPANT=()
for file in "${SHARED_KEYS[@]}"; do
  line="$(key_line "$file" --key)"; NEW_SHARED+=("$line")
done
for item in "${PARTICIPANT_KEYS[@]}"; do
  id="${item%%=*}"; file="${item#*=}"
  [ "$id" != "$item" ] && [ -n "$file" ] || die "--participant-key '$item': use ID=FILE.pub"
  [[ "$id" =~ ^[A-Za-z0-9_-]{1,64}$ ]] || die "--participant-key: '$id' is not a participant ID (ASCII letters, digits, - and _)"
  line="$(key_line "$file" --participant-key)"; NEW_PARTICIPANT+=("$id $line")
done
# An account is in one mode: with a ForceCommand (shared) the key's command= would be ignored, and without one
# (participant keys) a key with no command= would get a shell.
if [ -f "$KEYS_FILE" ]; then
  if grep -q '^command=' "$KEYS_FILE" && [ ${#SHARED_KEYS[@]} -gt 0 ]; then
    die "$KEYS_FILE holds participant keys (command=...): a shared --key needs another --account"
  fi
  if grep -q '^restrict' "$KEYS_FILE" && [ ${#PARTICIPANT_KEYS[@]} -gt 0 ]; then
    die "$KEYS_FILE holds shared keys: --participant-key needs another --account"
  fi
fi

# The study config as it is now, if there is one: a bad value stops the run here, before anything changes.
if [ -e "$CONFIG" ]; then
  [ -f "$CONFIG" ] && [ ! -L "$CONFIG" ] || die "--config $CONFIG: not a plain file"
  check="$(py -c '
import sys
try:
    from evorobogami.study.config import load_config
    load_config(sys.argv[1])
except Exception as exc:
    sys.exit(f"{type(exc).__name__}: {exc}")
' "$CONFIG" 2>&1)" || die "--config $CONFIG: $(echo "$check" | tail -n 1)"
fi
if [ -e "$SSHD_BLOCK" ] && ! block_is_ours; then
  die "$SSHD_BLOCK was not written for $ACCOUNT by this script: give another --sshd-config (one file per account)"
fi

# The server's configuration as sshd will read it with the new block: the main config with each Include that
# reads the block path naming the new block's file instead (sshd reads an Include's files in sorted order).
# Then every line sshd reads before the new block, Includes followed: a Match there that may select the account
# (anything but "Match User OTHER") must not set what the block sets, whatever client it names (sshd -T below
# can only try a few clients, and sshd takes the first value it reads): exit 4 with where it is.
candidate_main() {  # candidate_main NEW_BLOCK OUT: exit 3 when no Include of the main config reads the block
  py - "$SSHD_MAIN" "$SSHD_BLOCK" "$1" "$2" "$ACCOUNT" <<'PY'
import fnmatch, glob, os, re, shlex, sys
main, block, new, out, account = sys.argv[1:]
include = re.compile(r"^\s*include(?:\s*=\s*|\s+)(.*)$", re.IGNORECASE)
found, lines = 0, []
for line in open(main, encoding="utf-8"):
    match = include.match(line)
    if match:
        paths = []
        for pattern in shlex.split(match[1], comments=True):
            pattern = pattern if pattern.startswith("/") else os.path.join("/etc/ssh", pattern)
            files = set(glob.glob(pattern)) - {block}
            folder, name = os.path.split(pattern)
            if block == pattern or (os.path.dirname(block) == folder and not os.path.basename(block).startswith(".")
                                    and fnmatch.fnmatchcase(os.path.basename(block), name)):
                files.add(block)
            paths += [new if path == block else path for path in sorted(files)]
            found += block in files
        line = "Include " + " ".join(f'"{path}"' for path in paths) + "\n" if paths else "\n"
    lines.append(line)
open(out, "w", encoding="utf-8").writelines(lines)
if not found:
    sys.exit(3)
GUARDED = {"forcecommand", "authorizedkeysfile", "authorizedkeyscommand", "authorizedkeyscommanduser",
           "authorizedprincipalsfile", "authorizedprincipalscommand", "authorizedprincipalscommanduser",
           "trustedusercakeys", "authenticationmethods", "pubkeyauthentication", "passwordauthentication",
           "kbdinteractiveauthentication", "hostbasedauthentication", "permitemptypasswords", "disableforwarding",
           "allowtcpforwarding", "allowstreamlocalforwarding", "allowagentforwarding", "x11forwarding",
           "permittunnel", "permitopen", "permitlisten", "gatewayports", "permituserrc", "chrootdirectory",
           "permittty", "acceptenv", "setenv", "clientaliveinterval", "clientalivecountmax"}
shadow = None  # (file, line number, the Match line) of the Match whose block sshd is reading, if it may select us


def reaches_new(path, depth):
    global shadow
    if depth > 16:
        return False
    for number, line in enumerate(open(path, encoding="utf-8", errors="replace"), 1):
        try:
            words = shlex.split(line, comments=True)
        except ValueError:
            words = line.split()
        if not words:
            continue
        key, _, value = words[0].partition("=")
        key, values = key.lower(), ([value] if value else []) + words[1:]
        if key == "include":
            for pattern in values:
                pattern = pattern if pattern.startswith("/") else os.path.join("/etc/ssh", pattern)
                for name in sorted(glob.glob(pattern)):
                    if name == new or reaches_new(name, depth + 1):
                        return True
        elif key == "match":
            other = any(criterion.lower() == "user" and name != account and not set(name) & set("*?!,")
                        for criterion, name in zip(values[::2], values[1::2]))  # all of a Match's criteria apply
            shadow = None if other else (path, number, line.strip())
        elif shadow and key in GUARDED:
            print(f"{shadow[0]} line {shadow[1]} ('{shadow[2]}') may select the account and sets {words[0]} "
                  f"({path} line {number}) before the block: sshd would take its value", file=sys.stderr)
            sys.exit(4)
    return False


reaches_new(out, 0)
PY
}
# --- the new keys file, built here first: lines are keyed by the key itself, so that a rerun replaces a key's
# line, never duplicates it, and keeps the others.
COMMAND="$APP study --config $CONFIG --data $DATA"
KEYS_NEW="$TMP/authorized_keys"
if [ -f "$KEYS_FILE" ]; then cp "$KEYS_FILE" "$KEYS_NEW"; else : > "$KEYS_NEW"; fi
set_key() {  # set_key OPTIONS "type blob comment": replace any line with that blob, else append
  local options="$1" key="$2" blob
  blob="$(echo "$key" | awk '{print $2}')"
  grep -v -F -- " $blob" "$KEYS_NEW" > "$TMP/keys" || true
  echo "$options $key" >> "$TMP/keys"
  cat "$TMP/keys" > "$KEYS_NEW"
}
for line in "${NEW_SHARED[@]}"; do set_key "restrict,pty" "$line"; done
for item in "${NEW_PARTICIPANT[@]}"; do
  set_key "command=\"$COMMAND --participant ${item%% *}\",restrict,pty" "${item#* }"
done
if grep -q '^command=' "$KEYS_NEW"; then
  MODE=participant  # no ForceCommand: every key must carry its own command=, else it would get a shell
  ! grep -v -e '^command="[^"]* --participant [A-Za-z0-9_-]*",restrict,pty ' -e '^#' -e '^[[:space:]]*$' "$KEYS_NEW" |
    grep -q . || die "$KEYS_FILE holds a line without a participant's command=: fix or remove it, then rerun"
else
  MODE=shared
fi

# --- the new sshd block, built here first. ClientAlive* 5 s x 2:
# a frozen client's connection (and so its app process and the participant's lock) ends about 10-30 s later
# (15 s x 4 kept one for 142 s and another for over 826 s). AcceptEnv COLORTERM: a client that sends it
# (ssh -o SendEnv=COLORTERM) gets true colour.
BLOCK_NEW="$TMP/block"
{
  echo "$HEADER_PREFIX $ACCOUNT"  # the first line: what block_is_ours reads
  echo "# Rerun the script rather than editing this file: a rerun writes it anew."
  echo "Match User $ACCOUNT"
  [ "$MODE" = participant ] || echo "    ForceCommand $COMMAND"
  cat <<EOF
    AuthorizedKeysFile $KEYS_FILE
    AuthenticationMethods publickey
    AuthorizedKeysCommand none
    TrustedUserCAKeys none
    PermitTTY yes
    DisableForwarding yes
    PermitTunnel no
    PermitUserRC no
    AcceptEnv COLORTERM
    ClientAliveInterval 5
    ClientAliveCountMax 2
EOF
} > "$BLOCK_NEW"

# --- the check: the whole configuration with the new block, then what it gives the account.
status=0; earlier="$(candidate_main "$BLOCK_NEW" "$TMP/sshd_config" 2>&1)" || status=$?
[ "$status" -ne 3 ] || die "--sshd-main $SSHD_MAIN has no Include that reads $SSHD_BLOCK: sshd would never read the block"
SHADOWED=""; [ "$status" -ne 4 ] || SHADOWED="$(echo "$earlier" | tail -n 1)"  # refused after sshd -T's own checks
[ "$status" -eq 0 ] || [ "$status" -eq 4 ] || die "cannot read --sshd-main $SSHD_MAIN: $(echo "$earlier" | tail -n 1)"
checked="$("$SSHD" -t -f "$TMP/sshd_config" 2>&1)" ||
  die "sshd -t refuses the configuration with the new block (the previous block and keys are kept): $(echo "$checked" | tail -n 1)"
if [ "$MODE" = participant ]; then FORCED=none; else FORCED="$COMMAND"; fi
for connection in "host=localhost,addr=127.0.0.1" "host=client.example.org,addr=192.0.2.10" \
                  "host=client6.example.org,addr=2001:db8::10"; do
  effective="$("$SSHD" -T -f "$TMP/sshd_config" -C "user=$ACCOUNT,$connection" 2>&1)" ||
    die "sshd -T refuses the configuration with the new block: $(echo "$effective" | tail -n 1)"
  for wanted in "forcecommand $FORCED" "authorizedkeysfile $KEYS_FILE" "authenticationmethods publickey" \
                "authorizedkeyscommand none" "trustedusercakeys none" \
                "disableforwarding yes" "permittunnel no" "permituserrc no" "permituserenvironment no" \
                "permittty yes" "acceptenv COLORTERM" "clientaliveinterval 5" "clientalivecountmax 2"; do
    grep -qxF -- "$wanted" <<<"$effective" || die "for $ACCOUNT ($connection) sshd would not apply '$wanted' \
(it has '$(grep -i "^${wanted%% *} " <<<"$effective" | head -n 1)'): an earlier Match or setting in the server's \
configuration comes first; the previous block and keys are kept"
  done
done
[ -z "$SHADOWED" ] ||
  die "$SHADOWED; put the block before it (a file name that sorts first) or narrow that Match; the previous block and keys are kept"

# ------------------------------------------------------------------ changes
mkdir -p "$KEYS"; chown root:root "$KEYS"; chmod 0755 "$KEYS"
touch "$RECORD"; chown root:root "$RECORD"; chmod 0600 "$RECORD"
record() { grep -qxF -- "$*" "$RECORD" || echo "$*" >> "$RECORD"; }

# --- the account: a login shell (sshd runs ForceCommand through it), no password.
# Each change is recorded before it is made: a run killed in between leaves nothing --remove does not know of.
if ! getent passwd "$ACCOUNT" >/dev/null; then
  record account made
  useradd --create-home --user-group --shell /bin/sh --comment "EvoRobogami study participants" "$ACCOUNT"
  say "created account $ACCOUNT"
fi
# '*' (no password can match) rather than useradd's '!' (locked): sshd refuses public-key logins to a locked account.
usermod --password '*' "$ACCOUNT"
case "$(getent passwd "$ACCOUNT" | cut -d: -f7)" in
  */nologin|*/false|"") usermod --shell /bin/sh "$ACCOUNT"; say "gave $ACCOUNT the login shell /bin/sh" ;;
esac
GROUP="$(id -gn "$ACCOUNT")"

# --- read access to everything the app loads: the venv, the interpreter it links to, the project's packages.
# Ask the interpreter itself (a venv's python may be a link into a pyenv under /root, an editable install
# reads the checkout). Grants go to the account only, through ACLs: traverse (x) on the folders above,
# read (rX) inside.
mapfile -t NEEDED < <(py - <<'PY'
import importlib.util, os, sys
paths = {sys.base_prefix, sys.prefix, os.path.dirname(os.path.realpath(sys.executable))}
paths.update(p for p in sys.path if p and os.path.isdir(p))
for name in ("evorobogami", "evorobogami.sim", "evorobogami.render", "evorobogami.study", "evorobogami.tui",
             "evorobogami.evolution", "evorobogami.data"):  # found, not imported (a second or more each)
    spec = importlib.util.find_spec(name)
    if spec is None or spec.submodule_search_locations is None:
        sys.exit(f"{name} is not installed in {sys.prefix}")
    paths.update(spec.submodule_search_locations)
print(*sorted({os.path.realpath(p) for p in paths}), sep="\n")
PY
)
[ ${#NEEDED[@]} -gt 0 ] || die "--install $INSTALL: its Python cannot find EvoRobogami"
grant() {  # grant x|r PATH: traverse on a folder, or read on a tree, for the account only
  command -v setfacl >/dev/null ||
    die "$ACCOUNT cannot read $2; install the acl package (apt-get install acl) so this script can grant it, or install EvoRobogami where every user can read it (for example under /opt with a system Python)"
  record grant "$1" "$2"
  if [ "$1" = x ]; then
    setfacl -m "u:$ACCOUNT:x" "$2" || die "cannot grant $ACCOUNT traverse on $2 (no ACL support here?)"
    say "granted $ACCOUNT traverse (x, no listing) on $2"
  else
    setfacl -R -m "u:$ACCOUNT:rX" "$2" || die "cannot grant $ACCOUNT read on $2 (no ACL support here?)"
    say "granted $ACCOUNT read on $2"
  fi
}
# First the folders above (traverse only), then what is inside (read): rX includes x, so read is granted last.
mapfile -t ABOVE < <(for path in "${NEEDED[@]}"; do
  dir="$path"; while dir="$(dirname "$dir")" && [ "$dir" != / ]; do echo "$dir"; done
done | sort -u)
for dir in "${ABOVE[@]}"; do
  runuser -u "$ACCOUNT" -- test -x "$dir" || grant x "$dir"
done
for path in "${NEEDED[@]}"; do
  if ! runuser -u "$ACCOUNT" -- test -r "$path" -a -x "$path" ||
     [ -n "$(cd / && runuser -u "$ACCOUNT" -- find "$path" \( -type d \( ! -readable -o ! -executable \) -o ! -type d \
             ! -readable \) -print -quit 2>/dev/null)" ]; then
    grant r "$path"
  fi
done

# --- the data folder: the account writes it, nobody else reads it (the experimenter does as root).
if [ -e "$DATA" ]; then
  [ -d "$DATA" ] && [ ! -L "$DATA" ] || die "--data $DATA: not a folder"
  grep -qxF "data $DATA" "$RECORD" || record kept-data "$DATA"
else
  record data "$DATA"
  mkdir -p "$DATA"
fi
chown "$ACCOUNT:$GROUP" "$DATA"
chmod 0700 "$DATA"
runuser -u "$ACCOUNT" -- test -w "$DATA" -a -x "$DATA" ||
  die "$ACCOUNT cannot reach $DATA (a folder above it is closed to it): choose a --data outside it"

# --- the study config: root-owned, readable by the account, not writable by it (participants must not be
# able to change the protocol). An existing file is kept as it is.
mkdir -p "$(dirname "$CONFIG")"
if [ ! -e "$CONFIG" ]; then
  record config "$CONFIG"
  cat > "$CONFIG" <<EOF
# EvoRobogami study config for participants over SSH (made by scripts/setup-ssh-study.sh).
# Only the keys set here change the embedded defaults (docs/study/config.md), for example:
# simulations_per_environment = 11
# practice_time_limit_s = 600
# seed = 2022
# The data folder is the --data of the sshd ForceCommand: $DATA
EOF
  say "wrote $CONFIG"
else
  grep -qxF "config $CONFIG" "$RECORD" || record kept-config "$CONFIG"
fi
chown "root:$GROUP" "$CONFIG"
chmod 0640 "$CONFIG"
# One check, as the account, of what the sshd block will run: the interpreter, the app's modules, the config.
check="$(cd / && runuser -u "$ACCOUNT" -- "$PY" -I -c '
import sys
try:
    import evorobogami.tui.app
    from evorobogami.study.config import load_config
    load_config(sys.argv[1])
except Exception as exc:
    sys.exit(f"{type(exc).__name__}: {exc}")
' "$CONFIG" 2>&1)" || die "$ACCOUNT cannot start the app with $CONFIG: $(echo "$check" | tail -n 1)"

# --- in place: each copied beside its file (a hidden name, which no Include pattern reads), then renamed over it;
# the keys first (the block then names a complete file).
PLACING=("$KEYS/.$ACCOUNT.new.$$" "$(dirname "$SSHD_BLOCK")/.$(basename "$SSHD_BLOCK").new.$$")
# What a run killed here left (no other run is under way: the lock), then the new ones.
rm -f "$KEYS/.$ACCOUNT.new."* "$(dirname "$SSHD_BLOCK")/.$(basename "$SSHD_BLOCK").new."*
mkdir -p "$(dirname "$SSHD_BLOCK")"
install -o root -g root -m 0644 "$KEYS_NEW" "${PLACING[0]}"
install -o root -g root -m 0644 "$BLOCK_NEW" "${PLACING[1]}"
mv -f "${PLACING[0]}" "$KEYS_FILE"
mv -f "${PLACING[1]}" "$SSHD_BLOCK"
HOME_DIR="$(getent passwd "$ACCOUNT" | cut -d: -f6)"
if [ -s "$HOME_DIR/.ssh/authorized_keys" ] && [ "$(stat -c %u "$HOME_DIR/.ssh/authorized_keys")" -eq 0 ]; then
  say "note: sshd no longer reads $HOME_DIR/.ssh/authorized_keys for $ACCOUNT (its keys are in $KEYS_FILE); give its keys again with --key if they should log in"
fi
say "done: account $ACCOUNT ($MODE keys in $KEYS_FILE), data $DATA, config $CONFIG, sshd block $SSHD_BLOCK"
if [ "$RELOAD" -eq 1 ]; then
  reload_sshd || die "wrote $SSHD_BLOCK, but sshd was not reloaded"
else
  say "not reloaded (--no-reload): the block applies at sshd's next reload"
fi
say "participants: a terminal of at least 80x24 with TERM=xterm-256color (256 colours) or a true-colour one"
