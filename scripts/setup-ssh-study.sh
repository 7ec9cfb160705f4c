#!/usr/bin/env bash
# Sets up a study over SSH on this server: the study account, its data folder,
# the study config, read access to the whole install (interpreter and venv) for
# the account, its SSH keys; then prints the sshd_config block to add.
# Idempotent: run it again after adding keys or reinstalling. Run as root.
# Progress goes to stderr, the sshd block alone to stdout, so that
#   sudo scripts/setup-ssh-study.sh ... | sudo tee /etc/ssh/sshd_config.d/evorobogami.conf >/dev/null
#   sudo sshd -t && sudo systemctl reload ssh
# works (Debian's sshd_config includes that folder before anything else). Not "sudo ... > FILE": the
# redirection would run in the caller's own shell, which may not write /etc/ssh.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ARGS=("$@")
ACCOUNT=study
INSTALL="$ROOT/.venv"
DATA=/srv/evorobogami/study-data
CONFIG=/srv/evorobogami/study.toml
SHARED_KEYS=()
PARTICIPANT_KEYS=()
REMOVE=0
GRANTS=.evorobogami-grants  # in the account's home, root-owned: the ACL grants --remove takes back

usage() {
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
  --remove                undo it: remove the account (and its home) and the read access granted to
                          it; the data folder and the config are kept (they are the study's record)
                          and handed to the user who ran sudo (SUDO_USER; root without sudo)
  -h, --help              this text
EOF
}

die() { echo "setup-ssh-study: $*" >&2; exit 2; }
say() { echo "setup-ssh-study: $*" >&2; }

while [ "$#" -gt 0 ]; do
  case "$1" in
    --account) ACCOUNT="${2:?--account needs a name}"; shift 2 ;;
    --install) INSTALL="${2:?--install needs a folder}"; shift 2 ;;
    --data) DATA="${2:?--data needs a folder}"; shift 2 ;;
    --config) CONFIG="${2:?--config needs a file}"; shift 2 ;;
    --key) SHARED_KEYS+=("${2:?--key needs a public key file}"); shift 2 ;;
    --participant-key) PARTICIPANT_KEYS+=("${2:?--participant-key needs ID=FILE.pub}"); shift 2 ;;
    --remove) REMOVE=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) usage >&2; die "unknown option '$1'" ;;
  esac
done

if [ "$(id -u)" -ne 0 ]; then
  die "must run as root (it creates the account '$ACCOUNT' and sets owners and permissions): sudo $0 ${ARGS[*]}"
fi
[[ "$ACCOUNT" =~ ^[a-z_][a-z0-9_-]*$ ]] || die "--account '$ACCOUNT' is not a valid account name"
[ "$ACCOUNT" != root ] || die "--account root: use a dedicated account for participants"
[ ${#SHARED_KEYS[@]} -eq 0 ] || [ ${#PARTICIPANT_KEYS[@]} -eq 0 ] ||
  die "give --key (shared account, ID prompt) or --participant-key (one key per ID), not both: the sshd block differs"
for tool in useradd usermod runuser getent ssh-keygen; do
  command -v "$tool" >/dev/null || die "'$tool' is missing (Debian: apt-get install passwd util-linux openssh-client)"
done
INSTALL="$(realpath -m "$INSTALL")"; DATA="$(realpath -m "$DATA")"; CONFIG="$(realpath -m "$CONFIG")"
APP="$INSTALL/bin/evorobogami"
for path in "$INSTALL" "$DATA" "$CONFIG"; do  # they go into sshd_config and authorized_keys unquoted
  [[ ! "$path" =~ [[:space:]\"\'\\,] ]] || die "'$path': choose a path without spaces, quotes, commas or backslashes"
done
[ -x "$APP" ] || die "--install $INSTALL: no $APP (make it first: python3 -m venv $INSTALL && $INSTALL/bin/pip install -c $ROOT/requirements/constraints.txt $ROOT)"

if [ "$REMOVE" -eq 1 ]; then
  getent passwd "$ACCOUNT" >/dev/null || die "--remove: there is no account '$ACCOUNT'"
  home="$(getent passwd "$ACCOUNT" | cut -d: -f6)"
  if [ -f "$home/$GRANTS" ]; then
    while IFS= read -r item; do
      path="${item#?:}"
      if [ "${item%%:*}" = x ]; then setfacl -x "u:$ACCOUNT" "$path" || true; else setfacl -R -x "u:$ACCOUNT" "$path" || true; fi
    done < "$home/$GRANTS"
  fi
  pkill -KILL -u "$ACCOUNT" 2>/dev/null || true  # its sessions' processes, if any are left
  userdel --remove "$ACCOUNT" 2>/dev/null || userdel "$ACCOUNT"
  # The kept files would belong to a uid nobody has (and the next account made would inherit them):
  # hand them to whoever ran sudo, the data folder private to them as it was to the account.
  KEEPER="${SUDO_USER:-root}"
  getent passwd "$KEEPER" >/dev/null || KEEPER=root
  KEEPER_GROUP="$(id -gn "$KEEPER")"
  kept=()
  for path in "$DATA" "$CONFIG"; do
    [ -e "$path" ] || continue
    chown -R "$KEEPER:$KEEPER_GROUP" "$path"
    kept+=("$path")
  done
  if [ ${#kept[@]} -gt 0 ]; then
    say "removed account $ACCOUNT and its read access; kept ${kept[*]}, now owned by $KEEPER"
  else
    say "removed account $ACCOUNT and its read access; there was no $DATA or $CONFIG to keep"
  fi
  exit 0
fi

# --- the account: a login shell (sshd runs ForceCommand through it), no password, a home for ~/.ssh.
if ! getent passwd "$ACCOUNT" >/dev/null; then
  useradd --create-home --user-group --shell /bin/sh --comment "EvoRobogami study participants" "$ACCOUNT"
  say "created account $ACCOUNT"
fi
# '*' (no password can match) rather than useradd's '!' (locked): sshd refuses public-key logins to a locked account.
usermod --password '*' "$ACCOUNT"
case "$(getent passwd "$ACCOUNT" | cut -d: -f7)" in
  */nologin|*/false|"") usermod --shell /bin/sh "$ACCOUNT"; say "gave $ACCOUNT the login shell /bin/sh" ;;
esac
GROUP="$(id -gn "$ACCOUNT")"
HOME_DIR="$(getent passwd "$ACCOUNT" | cut -d: -f6)"

# --- read access to everything the app loads: the venv, the interpreter it links to, the project's packages.
# Ask the interpreter itself (a venv's python may be a link into a pyenv under /root, an editable install
# reads the checkout). Grants go to the account only, through ACLs: traverse (x) on the folders above,
# read (rX) inside.
mapfile -t NEEDED < <("$INSTALL/bin/python" - <<'PY'
import importlib.util, os, sys
paths = {sys.base_prefix, sys.prefix, os.path.dirname(os.path.realpath(sys.executable))}
paths.update(p for p in sys.path if p and os.path.isdir(p))
for name in ("evorobogami", "evorobogami.sim", "evorobogami.render", "evorobogami.study", "evorobogami.tui",
             "evorobogami.evolution", "evorobogami.data"):  # found, not imported (a second or more each)
    paths.update(importlib.util.find_spec(name).submodule_search_locations)
print(*sorted({os.path.realpath(p) for p in paths}), sep="\n")
PY
)
grant() {  # grant x|r PATH: traverse on a folder, or read on a tree, for the account only
  command -v setfacl >/dev/null ||
    die "$ACCOUNT cannot read $2; install the acl package (apt-get install acl) so this script can grant it, or install EvoRobogami where every user can read it (for example under /opt with a system Python)"
  if [ "$1" = x ]; then
    setfacl -m "u:$ACCOUNT:x" "$2" || die "cannot grant $ACCOUNT traverse on $2 (no ACL support here?)"
    say "granted $ACCOUNT traverse (x, no listing) on $2"
  else
    setfacl -R -m "u:$ACCOUNT:rX" "$2" || die "cannot grant $ACCOUNT read on $2 (no ACL support here?)"
    say "granted $ACCOUNT read on $2"
  fi
  echo "$1:$2" >> "$HOME_DIR/$GRANTS"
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
     [ -n "$(runuser -u "$ACCOUNT" -- find "$path" \( -type d \( ! -readable -o ! -executable \) -o ! -type d \
             ! -readable \) -print -quit 2>/dev/null)" ]; then
    grant r "$path"
  fi
done

# --- the data folder: the account writes it, nobody else reads it (the experimenter does as root).
mkdir -p "$(dirname "$DATA")"
mkdir -p "$DATA"
chown "$ACCOUNT:$GROUP" "$DATA"
chmod 0700 "$DATA"
runuser -u "$ACCOUNT" -- test -w "$DATA" -a -x "$DATA" ||
  die "$ACCOUNT cannot reach $DATA (a folder above it is closed to it): choose a --data outside it"

# --- the study config: root-owned, readable by the account, not writable by it (participants must not be
# able to change the protocol). An existing file is kept as it is.
mkdir -p "$(dirname "$CONFIG")"
if [ ! -e "$CONFIG" ]; then
  cat > "$CONFIG" <<EOF
# EvoRobogami study config for participants over SSH (made by scripts/setup-ssh-study.sh).
# Only the keys set here change the embedded defaults (README, "Study config"), for example:
# simulations_per_environment = 11
# practice_time_limit_s = 600
# seed = 2022
# The data folder is the --data of the sshd ForceCommand: $DATA
EOF
  say "wrote $CONFIG"
fi
chown "root:$GROUP" "$CONFIG"
chmod 0640 "$CONFIG"
# One check, as the account, of what the sshd block will run: the interpreter, the app's modules, the config.
check="$(cd / && runuser -u "$ACCOUNT" -- "$INSTALL/bin/python" -c '
import sys
try:
    import evorobogami.tui.app
    from evorobogami.study.config import load_config
    load_config(sys.argv[1])
except Exception as exc:
    sys.exit(f"{type(exc).__name__}: {exc}")
' "$CONFIG" 2>&1)" || die "$ACCOUNT cannot start the app with $CONFIG: $(echo "$check" | tail -n 1)"

# --- keys: ~/.ssh and authorized_keys owned by root, readable by the account (sshd reads them as the account),
# so the app's account cannot change who logs in. Lines are keyed by the key itself: a rerun replaces, never
# duplicates.
COMMAND="$APP study --config $CONFIG --data $DATA"
SSH_DIR="$HOME_DIR/.ssh"
KEYS_FILE="$SSH_DIR/authorized_keys"
mkdir -p "$SSH_DIR"
touch "$KEYS_FILE"
chown "root:$GROUP" "$SSH_DIR" "$KEYS_FILE"
chmod 0750 "$SSH_DIR"
chmod 0640 "$KEYS_FILE"

key_line() {  # the first key of a public key file: "type blob [comment]"
  local file="$1"
  [ -r "$file" ] || die "cannot read the public key file $file"
  ssh-keygen -l -f "$file" >/dev/null 2>&1 || die "$file is not an SSH public key"
  grep -v -e '^#' -e '^[[:space:]]*$' "$file" | head -n 1
}
set_key() {  # set_key OPTIONS "type blob comment": replace any line with that blob, else append
  local options="$1" key="$2" blob
  blob="$(echo "$key" | awk '{print $2}')"
  grep -v -F -- " $blob" "$KEYS_FILE" > "$KEYS_FILE.new" || true
  echo "$options $key" >> "$KEYS_FILE.new"
  chown "root:$GROUP" "$KEYS_FILE.new"; chmod 0640 "$KEYS_FILE.new"
  mv "$KEYS_FILE.new" "$KEYS_FILE"
}
# An account is in one mode: with a ForceCommand (shared) the key's command= would be ignored, and without
# one (participant keys) a key with no command= would get a shell. Checked before anything is written.
plain_keys="$(grep -v -e '^command=' -e '^[[:space:]]*$' -e '^#' "$KEYS_FILE" || true)"
if grep -q '^command=' "$KEYS_FILE" && [ ${#SHARED_KEYS[@]} -gt 0 ]; then
  die "$KEYS_FILE holds participant keys (command=...): a shared --key needs another --account"
fi
if [ -n "$plain_keys" ] && [ ${#PARTICIPANT_KEYS[@]} -gt 0 ]; then
  die "$KEYS_FILE holds shared keys: --participant-key needs another --account"
fi
for file in "${SHARED_KEYS[@]}"; do
  set_key "restrict,pty" "$(key_line "$file")"
  say "authorized $file for $ACCOUNT (the app asks for the participant ID)"
done
for item in "${PARTICIPANT_KEYS[@]}"; do
  id="${item%%=*}"; file="${item#*=}"
  [ "$id" != "$item" ] && [ -n "$file" ] || die "--participant-key '$item': use ID=FILE.pub"
  [[ "$id" =~ ^[A-Za-z0-9_-]{1,64}$ ]] || die "--participant-key: '$id' is not a participant ID (ASCII letters, digits, - and _)"
  set_key "command=\"$COMMAND --participant $id\",restrict,pty" "$(key_line "$file")"
  say "authorized $file for $ACCOUNT as participant $id"
done
if grep -q '^command=' "$KEYS_FILE"; then MODE=participant; else MODE=shared; fi

# --- the sshd block. ClientAlive* inside it, 5 s x 2: a frozen client's connection (and so its app process
# and the participant's lock) ends about 10-30 s later (15 s x 4 kept one for 142 s and another for over 826 s).
{
  echo "Match User $ACCOUNT"
  [ "$MODE" = participant ] || echo "    ForceCommand $COMMAND"
  cat <<EOF
    AuthenticationMethods publickey
    PermitTTY yes
    DisableForwarding yes
    PermitTunnel no
    PermitUserRC no
    ClientAliveInterval 5
    ClientAliveCountMax 2
# Participants need a terminal of at least 80x24 that shows 256 colours or true colour:
# TERM=xterm-256color (or COLORTERM=truecolor); e.g. ssh -t $ACCOUNT@this-server from such a window.
EOF
}
say "done: account $ACCOUNT ($MODE keys in $KEYS_FILE), data $DATA, config $CONFIG."
say "add the block above to a file in /etc/ssh/sshd_config.d/ (rerun with: | sudo tee /etc/ssh/sshd_config.d/evorobogami.conf >/dev/null), check it, then reload: sudo sshd -t && sudo systemctl reload ssh"
say "participants: a terminal of at least 80x24 with TERM=xterm-256color (256 colours) or a true-colour one"
