// fidelity dashboard: progressive enhancement only. Without this file every table reads, sorts
// (header links) and filters (the form) through the server; with it, sorting happens in place
// and the vendor and tier filters apply as they change, both kept in the address bar.
(function () {
  "use strict";

  function setParam(name, value) {
    var url = new URL(window.location.href);
    if (value) { url.searchParams.set(name, value); } else { url.searchParams.delete(name); }
    window.history.replaceState(null, "", url.toString());
    var hidden = document.querySelector('form[data-live-filter] input[type="hidden"][name="' + name + '"]');
    if (hidden) { hidden.value = value; }
  }

  function cellValue(row, index, numeric) {
    var raw = row.cells[index].getAttribute("data-sort");
    if (raw === null || raw === "") { return null; }
    return numeric ? parseFloat(raw) : raw.toLowerCase();
  }

  // same order as the server: by value (a tier cell's data-sort is its place on the ladder, zero-padded),
  // ties by profile id, rows without a value last
  function sortTable(table, th, desc) {
    var index = th.cellIndex, numeric = th.hasAttribute("data-numeric");
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    rows.sort(function (a, b) {
      var x = cellValue(a, index, numeric), y = cellValue(b, index, numeric);
      if (x === null || y === null) {
        if (x === y) { return a.dataset.profile < b.dataset.profile ? -1 : 1; }
        return x === null ? 1 : -1;
      }
      if (x !== y) { return (x < y ? -1 : 1) * (desc ? -1 : 1); }
      return a.dataset.profile < b.dataset.profile ? -1 : 1;
    });
    rows.forEach(function (r) { body.appendChild(r); });
    table.querySelectorAll("thead th[data-key]").forEach(function (h) {
      h.setAttribute("aria-sort", h === th ? (desc ? "descending" : "ascending") : "none");
    });
    setParam("sort", th.dataset.key);
    setParam("dir", desc ? "desc" : "asc");
  }

  document.querySelectorAll("table[data-sortable]").forEach(function (table) {
    table.querySelectorAll("thead th[data-key] a").forEach(function (link) {
      link.addEventListener("click", function (ev) {
        ev.preventDefault();
        var th = link.closest("th");
        sortTable(table, th, th.getAttribute("aria-sort") === "ascending");
      });
    });
  });

  var form = document.querySelector("form[data-live-filter]");
  var table = document.getElementById("fleet");
  if (form && table) {
    var selects = form.querySelectorAll("select[data-filter]");
    // GPUs without reports stay hidden unless the page was asked for them (reports=all)
    var everyGpu = new URL(window.location.href).searchParams.get("reports") === "all";
    var apply = function () {
      var shown = 0, total = 0;
      Array.prototype.forEach.call(table.tBodies[0].rows, function (row) {
        var ok = everyGpu || !row.hasAttribute("data-noreports");
        selects.forEach(function (s) { if (s.value && row.dataset[s.dataset.filter] !== s.value) { ok = false; } });
        row.hidden = !ok;
        total += 1;
        if (ok) { shown += 1; }
      });
      var count = document.querySelector("[data-count]");
      if (count) { count.textContent = shown + " of " + total; }
      var empty = document.querySelector("[data-empty]");
      if (empty) { empty.hidden = shown > 0; }
    };
    selects.forEach(function (s) {
      s.addEventListener("change", function () { setParam(s.name, s.value); apply(); });
    });
  }
})();
