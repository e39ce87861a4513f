# metrics.csv only (it is written with every backend). The default of LoggerConfig.
backend: csv
