from qftlab.cli import main

raise SystemExit(main())
