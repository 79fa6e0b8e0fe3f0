// The gallery index (gallery/index.html): the clip list is JSON in #clips and this
// script keeps one page of cards in the DOM. State (sort, filter, page) lives in the
// URL fragment. Inlined into the page when it is written: no request, works from disk.
(function () {
  'use strict';
  var ALL = JSON.parse(document.getElementById('clips').textContent);
  var grid = document.getElementById('grid'), q = document.getElementById('q');
  var PAGE = parseInt(grid.dataset.pageSize, 10) || 48;
  var folderSel = document.getElementById('folder'), statusSel = document.getElementById('status');
  var count = document.getElementById('count');
  var reduce = window.matchMedia ? window.matchMedia('(prefers-reduced-motion: reduce)') : {matches: false};
  var state = {q: '', folder: '*', status: '*', sort: 'name', desc: false, page: 1, tags: []};
  var NUM = {duration: 'du', frames: 'f', keyframes: 'k', steps: 'sp', distance: 'di', turns: 'tu'};
  var SORTS = Array.prototype.map.call(document.querySelectorAll('.sort button'), function (b) { return b.dataset.sort; });
  // Content tags: each clip's are bits of c.t, in the order of the tag buttons (none on an old archive).
  var tagButtons = Array.prototype.slice.call(document.querySelectorAll('.tags button.tag'));
  var TAGS = tagButtons.map(function (b) {
    return {name: b.dataset.tag, bit: parseInt(b.dataset.bit, 10), label: b.firstChild.textContent.trim(), button: b};
  });
  var tagClear = document.getElementById('tags-clear');
  function tagBits(names) {
    return TAGS.reduce(function (m, t) { return names.indexOf(t.name) >= 0 ? m | t.bit : m; }, 0);
  }

  function readHash() {
    var h = location.hash.replace(/^#/, '');
    state.tags = [];
    h.split('&').forEach(function (kv) {
      if (!kv) return;
      var i = kv.indexOf('='), k = decodeURIComponent(i < 0 ? kv : kv.slice(0, i));
      var v = i < 0 ? '' : decodeURIComponent(kv.slice(i + 1));
      if (k === 'page') state.page = Math.max(1, parseInt(v, 10) || 1);
      else if (k === 'desc') state.desc = v === '1';
      else if (k === 'tags') state.tags = v.split(',').filter(function (n) { return tagBits([n]); });
      else if (k in state) state[k] = v;
    });
    if (SORTS.indexOf(state.sort) < 0) state.sort = 'name';
  }
  function writeHash() {
    var parts = [];
    ['q', 'folder', 'status', 'sort'].forEach(function (k) {
      var def = {q: '', folder: '*', status: '*', sort: 'name'}[k];
      if (state[k] !== def) parts.push(k + '=' + encodeURIComponent(state[k]));
    });
    if (state.tags.length) parts.push('tags=' + state.tags.map(encodeURIComponent).join(','));
    if (state.desc) parts.push('desc=1');
    if (state.page > 1) parts.push('page=' + state.page);
    var h = parts.length ? '#' + parts.join('&') : location.pathname + location.search;
    try { history.replaceState(null, '', h); } catch (e) { /* file:// in some browsers */ }
  }
  function cmpName(a, b) {
    var x = a.n.toLowerCase(), y = b.n.toLowerCase();
    return x < y ? -1 : x > y ? 1 : (a.s < b.s ? -1 : a.s > b.s ? 1 : 0);
  }
  function sorted(list) {
    var key = NUM[state.sort], sign = state.desc ? -1 : 1;
    return list.slice().sort(function (a, b) {
      var c = 0;
      if (key) {
        var x = a[key], y = b[key];
        if (x == null || y == null) {  // clips without the number last, either way
          if (x == null && y == null) return cmpName(a, b);
          return x == null ? 1 : -1;
        }
        c = (x - y) * sign;
      } else if (state.sort === 'status') {
        c = ((a.st === 'failed' ? 0 : 1) - (b.st === 'failed' ? 0 : 1)) * sign;
      } else {
        c = cmpName(a, b) * sign;
      }
      return c || cmpName(a, b);
    });
  }
  function filtered() {  // every filter but the tags
    var words = state.q.toLowerCase().split(/\s+/).filter(Boolean);
    return ALL.filter(function (c) {
      if (state.folder !== '*' && c.d !== state.folder) return false;
      if (state.status !== '*' && c.st !== state.status) return false;
      var hay = (c.n + ' ' + c.s + ' ' + (c.e || '')).toLowerCase();
      return words.every(function (w) { return hay.indexOf(w) >= 0; });
    });
  }
  function withTags(list, mask) {
    return mask ? list.filter(function (c) { return ((c.t || 0) & mask) === mask; }) : list;
  }
  function showTagCounts(shown) {
    // Each tag's count: the clips shown now that also have it (what pressing it would leave).
    var on = tagBits(state.tags);
    TAGS.forEach(function (t) {
      var n = 0;
      for (var i = 0; i < shown.length; i++) if ((shown[i].t || 0) & t.bit) n++;
      var pressed = (on & t.bit) !== 0;
      t.button.querySelector('.n').textContent = n;
      t.button.setAttribute('aria-pressed', pressed ? 'true' : 'false');
      t.button.disabled = !pressed && n === 0;
    });
    if (tagClear) tagClear.hidden = !state.tags.length;
  }
  function el(tag, cls, text) {
    var e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text != null) e.textContent = text;
    return e;
  }
  function meta(c) {
    var m = [];
    if (c.f != null) m.push(c.f + ' frames');
    if (c.du != null) m.push(c.du.toFixed(2) + ' s');
    if (c.k != null) m.push(c.k + ' keyframes');
    if (c.sp) m.push(c.sp + ' steps');
    if (c.di != null && c.di >= 0.05) m.push(c.di.toFixed(1) + ' m');
    if (c.tu != null && c.tu >= 45) m.push('turns ' + Math.round(c.tu) + '\u00b0');
    return m.join(' \u00b7 ');
  }
  function play(card, c) {
    if (!c.v || reduce.matches || card.querySelector('img.pv')) return;
    var pv = el('img', 'pv');
    pv.alt = '';  // decorative: the card image says the same
    pv.src = c.v;
    card.querySelector('a.img').appendChild(pv);
  }
  function stop(card) {
    var pv = card.querySelector('img.pv');
    if (pv) pv.remove();  // removed, not hidden: the loop stops and restarts from its start
  }
  function card(c) {
    var f = el('article', 'card' + (c.st === 'failed' ? ' failed' : ''));
    f.dataset.source = c.s;
    if (c.st === 'ok') {
      var a = el('a', 'img');
      a.href = c.p;
      var img = el('img', 'card-img');
      img.loading = 'lazy';
      img.alt = c.n;
      if (c.iw) { img.width = c.iw; img.height = c.ih; }
      img.src = c.i;
      a.appendChild(img);
      f.appendChild(a);
      f.addEventListener('mouseenter', function () { play(f, c); });
      f.addEventListener('mouseleave', function () { stop(f); });
      f.addEventListener('focusin', function () { play(f, c); });
      f.addEventListener('focusout', function () { stop(f); });
    } else {
      f.appendChild(el('p', 'msg', c.e));
    }
    var cap = el('div', 'cap');
    var name = el('div', 'name');
    if (c.st === 'ok') {
      var link = el('a', 'clip-link', c.n);
      link.href = c.p;
      name.appendChild(link);
    } else {
      name.textContent = c.n;
    }
    name.title = c.s;
    cap.appendChild(name);
    var m = el('div', 'meta');
    m.appendChild(document.createTextNode((c.d ? c.d + '/ \u00b7 ' : '') + (c.st === 'ok' ? meta(c) : 'failed')));
    if (c.w) m.appendChild(el('span', 'warn', ' \u00b7 ' + c.w + ' warning' + (c.w > 1 ? 's' : '')));
    cap.appendChild(m);
    if (c.t) {
      var chips = el('div', 'chips');
      TAGS.forEach(function (t) { if (c.t & t.bit) chips.appendChild(el('span', 'tag', t.label)); });
      cap.appendChild(chips);
    }
    f.appendChild(cap);
    return f;
  }
  function render() {
    var shown = withTags(filtered(), tagBits(state.tags));
    showTagCounts(shown);
    var list = sorted(shown);
    var pages = Math.max(1, Math.ceil(list.length / PAGE));
    state.page = Math.min(Math.max(1, state.page), pages);
    var start = (state.page - 1) * PAGE, slice = list.slice(start, start + PAGE);
    var frag = document.createDocumentFragment();
    slice.forEach(function (c) { frag.appendChild(card(c)); });
    grid.replaceChildren(frag);
    if (!slice.length) grid.appendChild(el('p', 'empty', 'No clip matches.'));
    count.textContent = list.length ? ((start + 1) + '\u2013' + (start + slice.length) + ' of ' + list.length +
      ' clips \u00b7 page ' + state.page + ' of ' + pages) : '0 clips';
    document.querySelectorAll('.pager .prev').forEach(function (b) { b.disabled = state.page <= 1; });
    document.querySelectorAll('.pager .next').forEach(function (b) { b.disabled = state.page >= pages; });
    document.querySelectorAll('.sort button').forEach(function (b) {
      var on = b.dataset.sort === state.sort;
      b.setAttribute('aria-pressed', on ? 'true' : 'false');
      b.querySelector('.dir').textContent = on ? (state.desc ? ' \u2193' : ' \u2191') : '';
    });
    q.value = state.q; folderSel.value = state.folder; statusSel.value = state.status;
    document.body.dataset.ready = '1';
    writeHash();
  }
  function go(page) { state.page = page; render(); window.scrollTo(0, 0); }

  q.addEventListener('input', function () { state.q = q.value; state.page = 1; render(); });
  folderSel.addEventListener('change', function () { state.folder = folderSel.value; state.page = 1; render(); });
  statusSel.addEventListener('change', function () { state.status = statusSel.value; state.page = 1; render(); });
  TAGS.forEach(function (t) {
    t.button.addEventListener('click', function () {
      var i = state.tags.indexOf(t.name);
      if (i >= 0) state.tags.splice(i, 1); else state.tags.push(t.name);
      state.page = 1; render();
    });
  });
  if (tagClear) tagClear.addEventListener('click', function () { state.tags = []; state.page = 1; render(); });
  document.querySelectorAll('.sort button').forEach(function (b) {
    b.addEventListener('click', function () {
      if (state.sort === b.dataset.sort) state.desc = !state.desc;
      else { state.sort = b.dataset.sort; state.desc = false; }
      state.page = 1; render();
    });
  });
  document.querySelectorAll('.pager .prev').forEach(function (b) { b.addEventListener('click', function () { go(state.page - 1); }); });
  document.querySelectorAll('.pager .next').forEach(function (b) { b.addEventListener('click', function () { go(state.page + 1); }); });
  var failedLink = document.getElementById('show-failed');
  if (failedLink) failedLink.addEventListener('click', function (e) {
    e.preventDefault(); state.status = 'failed'; state.page = 1; render();
  });
  document.addEventListener('keydown', function (e) {
    var t = e.target, typing = t && (t.tagName === 'INPUT' || t.tagName === 'SELECT' || t.tagName === 'TEXTAREA');
    if (e.altKey || e.ctrlKey || e.metaKey) return;
    if (e.key === '/' && !typing) { e.preventDefault(); q.focus(); q.select(); return; }
    if (typing) { if (e.key === 'Escape') t.blur(); return; }
    if (e.key === 'j' || e.key === 'k') {
      var cards = Array.prototype.slice.call(grid.querySelectorAll('.card a.clip-link'));
      if (!cards.length) return;
      var i = cards.indexOf(document.activeElement);
      i = i < 0 ? 0 : Math.min(Math.max(i + (e.key === 'j' ? 1 : -1), 0), cards.length - 1);
      cards[i].focus(); e.preventDefault();
    } else if (e.key === 'ArrowRight' && !document.querySelector('.pager .next').disabled) {
      go(state.page + 1); e.preventDefault();
    } else if (e.key === 'ArrowLeft' && state.page > 1) {
      go(state.page - 1); e.preventDefault();
    }
  });
  window.addEventListener('hashchange', function () { readHash(); render(); });
  readHash();
  render();
})();
