from padpose.cli import main

raise SystemExit(main())
