"""`python -m site_dashboard --config config/site.toml` (docs/site-dashboard.md)."""

import sys

from .main import main

sys.exit(main())
