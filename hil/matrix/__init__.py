"""The WSP test programme as a scenario matrix.

A matrix file (TOML, `matrices/` here for the shipped ones) declares blocks of axes;
each block's cross product gives physical cases, identified by a hash of their axis
values. Every case runs once per controller; the ideal reference runs once per case.

Modules, one concept each: `axes` (the axes, their values and grammar), `spec`
(reading and checking a matrix file), `cases` (expansion, ids, sampling), `build`
(a case's Scenario and WagonParams), `controllers` (the --controller list),
`runner` (the work of one run, in a worker), `executors` (process pool and Dask),
`schedule` (ideal first, then the controllers, results as they finish), `results`
(results.csv, append and resume), `programme` (one matrix run into a folder),
`summary`, `acceptance` (the qualification verdict in the summary), `figures`,
`progress`, `sweep` (calibration combinations and their
ranking), `tomlwrite` (writing calibration files), `errors`.
"""
