// A clip page (gallery/clip.html): keys to the previous/next clip and back to the index.
document.addEventListener('keydown', function (e) {
  if (e.altKey || e.ctrlKey || e.metaKey) return;
  var t = e.target;
  if (t && (t.tagName === 'INPUT' || t.tagName === 'TEXTAREA' || t.isContentEditable)) return;
  var rel = {ArrowLeft: 'prev', k: 'prev', ArrowRight: 'next', j: 'next', u: 'index', Escape: 'index'}[e.key];
  var a = rel && document.querySelector('nav.clips a[rel="' + rel + '"]');
  if (a) { e.preventDefault(); location.href = a.href; }
});
