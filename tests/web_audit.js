// Accessibility basics of one page, run in the browser by test_web_pages.py: tables have captions
// and column scopes, controls have labels, charts have names, and text contrast holds WCAG AA
// (4.5:1; 3:1 for large text), text colour blended over the first opaque background behind it.
() => {
  const problems = [];
  const parse = c => { const m = c.match(/[\d.]+/g).map(Number); return m.length === 3 ? [...m, 1] : m; };
  const lum = ([r, g, b]) => { const f = v => { v /= 255; return v <= 0.03928 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4; };
                               return 0.2126 * f(r) + 0.7152 * f(g) + 0.0722 * f(b); };
  const background = el => {
    for (let e = el; e; e = e.parentElement) {
      const c = parse(getComputedStyle(e).backgroundColor);
      if (c[3] > 0) return c;
    }
    return [255, 255, 255, 1];
  };
  document.querySelectorAll('table').forEach(t => {
    if (!t.caption || !t.caption.textContent.trim()) problems.push('table without caption: #' + t.id);
    t.querySelectorAll('thead th').forEach(th => { if (th.scope !== 'col') problems.push('th without scope in #' + t.id); });
  });
  document.querySelectorAll('select, input:not([type=hidden]), textarea').forEach(el => {
    if (!el.labels.length && !el.getAttribute('aria-label')) problems.push('unlabelled control: ' + (el.id || el.name));
  });
  document.querySelectorAll('svg').forEach(s => { if (!s.getAttribute('aria-label')) problems.push('svg without label'); });
  if (!document.documentElement.lang) problems.push('no lang');
  if (document.querySelectorAll('h1').length !== 1) problems.push('not one h1');
  let checked = 0;
  document.querySelectorAll('body *').forEach(el => {
    const own = [...el.childNodes].some(n => n.nodeType === 3 && n.textContent.trim());
    if (!own || !el.getClientRects().length || el.closest('.sr-only, [hidden]')) return;
    const style = getComputedStyle(el);
    if (style.visibility === 'hidden') return;
    const fg = parse(el instanceof SVGElement ? style.fill : style.color);
    const bg = background(el instanceof SVGElement ? el.closest('svg') : el);
    const a = fg[3], mix = [0, 1, 2].map(i => fg[i] * a + bg[i] * (1 - a));
    const [l1, l2] = [lum(mix), lum(bg)].sort((x, y) => y - x);
    const ratio = (l1 + 0.05) / (l2 + 0.05);
    const size = parseFloat(style.fontSize), bold = parseInt(style.fontWeight, 10) >= 700;
    const need = size >= 24 || (bold && size >= 18.66) ? 3 : 4.5;
    checked += 1;
    if (ratio < need) problems.push(`contrast ${ratio.toFixed(2)} < ${need}: "${el.textContent.trim().slice(0, 30)}"`);
  });
  return {problems, checked};
}
