// Checks of tests/browser/test_legibility.py, run in the page: each section, from its
// "//== NAME" line to the next, is one function expression.

//== PROBLEMS
// What is wrong with the view shown: a list of problems in words (empty when all is legible).
() => {
  const out = [];
  const R = (e) => e.getBoundingClientRect();
  const inside = (a, b, tol = 1.5) => a.left >= b.left - tol && a.right <= b.right + tol
    && a.top >= b.top - tol && a.bottom <= b.bottom + tol;
  const cards = [...document.querySelectorAll('main .card')].filter(c => c.offsetParent);
  for (const c of cards) {
    const name = c.id || c.querySelector('h2')?.textContent || '?';
    if (c.scrollWidth > c.clientWidth + 1) out.push(`card ${name} scrolls sideways (${c.scrollWidth} > ${c.clientWidth})`);
    const h2 = c.querySelector('header h2');
    if (h2 && h2.scrollWidth > h2.clientWidth + 1) out.push(`title of ${name} cut: ${h2.textContent}`);
    for (const p of c.querySelectorAll('p, td, th')) {
      if (p.offsetParent && p.scrollWidth > p.clientWidth + 1 && getComputedStyle(p).overflow !== 'visible')
        out.push(`text cut in ${name}: ${p.textContent.slice(0, 60)}`);
    }
    for (const d of c.querySelectorAll('.plot[data-drawn]')) {
      if (!d.offsetParent || !d._fullLayout) continue;
      const svg = d.querySelector('.main-svg');
      if (svg && Math.abs(R(svg).width - d.clientWidth) > 2)
        out.push(`${d.id}: graph ${Math.round(R(svg).width)} px wide in a ${d.clientWidth} px box`);
      const box = R(d);
      const texts = [...d.querySelectorAll('.annotation-text-g, .xtitle, .ytitle, .legendtext, .xtick text, .ytick text, .colorbar text')]
        .filter(e => R(e).width > 0);
      for (const e of texts) {
        if (!inside(R(e), box)) out.push(`${d.id}: "${e.textContent}" outside its graph`);
        if (!inside(R(e), R(c))) out.push(`${d.id}: "${e.textContent}" outside its card`);
      }
      // the key's entries, the axis titles and the tick labels overlap none of each other
      const key = [...d.querySelectorAll('.legendtext, .xtitle, .ytitle, .xtick text')].filter(e => R(e).width > 0);
      for (let i = 0; i < key.length; i += 1) {
        for (const b of key.slice(i + 1)) {
          const a = R(key[i]), r = R(b);
          const w = Math.min(a.right, r.right) - Math.max(a.left, r.left);
          const h = Math.min(a.bottom, r.bottom) - Math.max(a.top, r.top);
          if (w > 0.5 && h > 0.5) out.push(`${d.id}: "${key[i].textContent}" and "${b.textContent}" overlap`);
        }
      }
      const labels = [...d.querySelectorAll('.annotation-text-g')].map(e => ({t: e.textContent, r: R(e)}));
      const m = c.querySelector('.selection-marker:not([hidden]) span');
      if (m && R(m).width > 0 && d.dataset.kind !== 'histogram') labels.push({t: 'selected ' + m.textContent, r: R(m)});
      if (m && R(m).width > 0 && !inside(R(m), box)) out.push(`${d.id}: the selection's label outside the graph`);
      const ring = c.querySelector('.selection-marker.ring:not([hidden])');
      for (let i = 0; i < labels.length; i += 1) {
        const a = labels[i].r;
        for (const b of labels.slice(i + 1)) {
          const w = Math.min(a.right, b.r.right) - Math.max(a.left, b.r.left);
          const h = Math.min(a.bottom, b.r.bottom) - Math.max(a.top, b.r.top);
          if (w > 0.5 && h > 0.5) out.push(`${d.id}: labels "${labels[i].t}" and "${b.t}" overlap`);
        }
        if (ring && d.dataset.kind === 'density' && !labels[i].t.startsWith('selected ')) {
          const r = R(ring);
          if (a.left < r.right && r.left < a.right && a.top < r.bottom && r.top < a.bottom)
            out.push(`${d.id}: the ring hides "${labels[i].t}"`);
        }
      }
    }
  }
  return out;
}

//== EXPORTS
// The PNG figure of every drawn plot of the view, rendered as the SVG plotly would rasterise:
// what is in it, and anything drawn outside the image.
async () => {
  const out = [];
  const divs = [...document.querySelectorAll('main .card .plot[data-drawn]')].filter(d => d.offsetParent && d.data && d.data.length);
  for (const d of divs) {
    const { exportFigureOf } = await import("/js/app.js");
    const f = exportFigureOf(d);
    const url = await Plotly.toImage(f, {format: 'svg', width: 1100, height: 720});
    const host = document.createElement('div');
    host.style.cssText = 'position:absolute;left:0;top:0';
    host.innerHTML = decodeURIComponent(url.slice(url.indexOf(',') + 1));
    document.body.append(host);
    const s = host.querySelector('svg').getBoundingClientRect();
    const outside = [...host.querySelectorAll('text, .shapelayer path, .legend rect.bg')].filter(e => {
      const r = e.getBoundingClientRect();
      return r.width > 0 && (r.left < s.left - 1 || r.right > s.right + 1 || r.top < s.top - 1 || r.bottom > s.bottom + 1);
    }).map(e => e.textContent || e.getAttribute('d')?.slice(0, 30));
    const title = host.querySelector('.gtitle')?.textContent ?? '';
    const legend = [...host.querySelectorAll('.legendtext')].map(e => e.textContent);
    host.remove();
    out.push({id: d.id, kind: d.dataset.kind, title, cardTitle: d.closest('.card').dataset.title ?? d.closest('.card').querySelector('h2').textContent,
              legend, outside});
  }
  return out;
}

//== REPORT_CHECK
// Each figure of the offline report: title, axis titles, text outside the image, reference
// lines and their names, labels, colour scale.
() => [...document.querySelectorAll('.fig')].map(d => {
  const L = d._fullLayout || {};
  const axes = Object.keys(L).filter(k => /^[xy]axis\d*$/.test(k)).map(k => ({axis: k, title: (L[k].title || {}).text || ''}));
  const shown = [...d.querySelectorAll('.xtitle, .ytitle, [class^="x"][class$="title"], [class^="y"][class$="title"]')].map(e => e.textContent);
  const s = d.querySelector('.main-svg')?.getBoundingClientRect();
  const outside = s ? [...d.querySelectorAll('text')].filter(e => { const r = e.getBoundingClientRect();
    return r.width > 0 && (r.left < s.left - 1 || r.right > s.right + 1 || r.top < s.top - 1 || r.bottom > s.bottom + 1); })
    .map(e => e.textContent) : ['no graph'];
  const lines = (d.data || []).filter(t => t.mode === 'lines' && Array.isArray(t.x) && t.x.includes(null) && t.text)
    .map(t => ({name: t.name, xs: t.x.filter(v => v !== null), n: t.x.filter(v => v !== null).length / 2, names: t.text.filter(v => v !== null)}));
  const labels = (L.annotations || []).map(a => ({text: a.text, x: a.x}));
  const scale = (d.data || []).some(t => t.marker && t.marker.showscale && t.marker.colorbar && t.marker.colorbar.title.text)
    && Boolean(d.querySelector('.colorbar'));
  return {builder: d.dataset.builder, drawn: d.dataset.drawn === 'true', title: d.querySelector('.gtitle')?.textContent || '',
          axes, shown, outside, lines, labels, scale};
})
