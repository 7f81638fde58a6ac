// plotly.js core (with the scatter trace) and the other trace types the dashboard draws.
// A trace type used in frontend/js must be registered here: tests/browser/test_plotly_bundle.py
// checks it against the sources.
var Plotly = require('plotly.js/lib/core');

Plotly.register([
    require('plotly.js/lib/bar'),
    require('plotly.js/lib/scattergl'),
]);

module.exports = Plotly;
