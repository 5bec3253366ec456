from hullplanner_app.cli import main

raise SystemExit(main())
