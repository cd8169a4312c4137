"""The synthesis benchmark's machinery (``ocon bench``), split by job; data flows one way:

    config      BenchConfig, Case: what determines a run
    protocol    the task protocol: what a task ("bennett", "path") tells the bench so that it plugs in
    bennett/    the paper's task: problems, worker side (runner), scoring and aggregation
    path/       path synthesis: the same three jobs
    plan        the typed Task, shard names and hashes, shard files
    worker      run_task: one task in any process
    executors   serial, process pool, Ray
    aggregate   joining shards, statistics, speed ratios, means over seeds (shared by every task)
    run         the run loop: problems -> plan -> execute (resuming) -> score -> aggregate

The report (``benchmarks.report``) reads what ``run`` returns and writes the files;
``benchmarks.synthesis.run`` does both. Nothing here imports the report.
"""
