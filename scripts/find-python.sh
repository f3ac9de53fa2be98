#!/bin/sh
# Print the path of a Python interpreter >= 3.12, or fail with a message.
# Looks on PATH first, then in pyenv's installed versions (oldest supported first,
# matching the interpreter the lock file was made with).
ok() { "$@" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' >/dev/null 2>&1; }
for exe in python3.12 python3.13 python3; do
    if command -v "$exe" >/dev/null 2>&1 && ok "$exe"; then
        "$exe" -c 'import sys; print(sys.executable)'; exit 0
    fi
done
if command -v pyenv >/dev/null 2>&1; then
    root=$(pyenv root)
    for v in $(pyenv versions --bare 2>/dev/null | grep -E '^3\.(1[2-9])(\.[0-9]+)?$' | sort -V); do
        exe="$root/versions/$v/bin/python3"
        if [ -x "$exe" ] && ok "$exe"; then echo "$exe"; exit 0; fi
    done
fi
echo "error: bayes_modirl needs Python >= 3.12; none found on PATH or in pyenv" >&2
exit 1
