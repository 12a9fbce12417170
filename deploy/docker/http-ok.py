#!/opt/venv/bin/python
"""Health check over HTTP (the dashboard's /healthz: bus connected, store readable): exit 0 on a 2xx answer.

usage: fgc-http-ok URL [TIMEOUT_S=4]
"""

import sys
import urllib.error
import urllib.request


def main() -> int:
    url = sys.argv[1]
    timeout = float(sys.argv[2]) if len(sys.argv) > 2 else 4.0
    try:
        with urllib.request.urlopen(url, timeout=timeout) as answer:
            body = answer.read(500).decode("utf-8", "replace")
            print(f"{url}: {answer.status} {body}")
            return 0
    except urllib.error.HTTPError as exc:
        print(f"{url}: {exc.code} {exc.read(500).decode('utf-8', 'replace')}", file=sys.stderr)
    except (OSError, ValueError) as exc:
        print(f"{url}: {exc}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
